"""Learning within CI: minutes of Algorithm 2 on RC-2 beat the untrained policy on held-out episodes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.batch import collate
from common.policy.losses import compute_loss
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy
from common.train.config import train_preset
from common.train.loop import Trainer
from common.train.transitions import batch_from_steps
from tests.fakes import FakeRenderer

pytestmark = pytest.mark.slow


def _held_out(trainer: Trainer) -> dict[str, float]:
    """Loss and accuracy per head on every state of expert episodes on test scenes 0..9."""
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    steps = [
        step
        for index in range(10)
        for step in run_episode(env, ExpertPolicy(), seed=index, index=index, episode_id=index)
    ]
    env.close()
    wire = batch_from_steps("held-out", 0, steps)
    batch = collate(wire.transitions, wire.instructions, trainer.policy_config)
    trainer.model.eval()
    with torch.no_grad():
        return compute_loss(trainer.model, batch).metrics()


def test_a_few_minutes_of_training_beat_the_untrained_policy(tmp_path: Path) -> None:
    torch.set_num_threads(1)
    # Batch 32, 512 frames and 2,048 samples (a minute and a bit on one core). The preset's lr of 1e-3
    # (measured at batch 64 over an hour) was too noisy here to hold the 0.6 ratio every time (0.63
    # once); at 6e-4 and a uniform replay the ratio was 0.546, 0.537 and 0.511 for seeds 0-2 (3e-4 and
    # twice the samples: 0.517). No probe: this test measures its own held-out set.
    config = train_preset(
        "rc2-cpu",
        envs=4,
        steps_per_epoch=128,
        samples_per_epoch=512,
        batch_size=32,
        replay_size=4096,
        lr=6e-4,
        replay_mode_weights={},
        heldout_states=0,
    )
    trainer = Trainer(config, tmp_path, renderer=FakeRenderer)
    before = _held_out(trainer)
    trainer.run(frames=512, progress=False)
    after = _held_out(trainer)
    trainer.close()
    assert after["loss"] < 0.6 * before["loss"], (before["loss"], after["loss"])
    # Held-out agreement with the expert's mode: about 1 in 7 untrained, 2.7 times that after 512 frames.
    assert after["accuracy/mode"] >= max(2 * before["accuracy/mode"], before["accuracy/mode"] + 0.15)
    assert after["accuracy/shape"] > before["accuracy/shape"]
