"""Steps -> a TransitionBatch on the wire -> the same training batch as the steps' own observations."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.batch import collate
from common.policy.config import preset
from common.policy.obs import observation_tensors
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.transitions import batch_from_steps, transition_from_step
from common.wire import codec
from common.wire.images import decompress_image
from common.wire.messages import SampleBatch, TransitionBatch
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def steps() -> list[Step]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test", selective_modification=True)
    found = [
        s for seed in (0, 1) for s in run_episode(env, ExpertPolicy(), seed=seed, index=seed, episode_id=seed)
    ]
    env.close()
    return found


def test_a_batch_carries_each_instruction_image_once_and_the_steps_fields(steps: list[Step]) -> None:
    batch = codec.decode(codec.encode(batch_from_steps("actor-1", 5, steps)), TransitionBatch)
    assert (batch.actor_run_id, batch.seq, len(batch.transitions)) == ("actor-1", 5, len(steps))
    distinct = {
        (s.episode_id, s.observation["target_image"].tobytes())
        for s in steps
        if s.observation["target_image"].any()
    }
    assert len(batch.instructions) == len(distinct)
    for step, wire in zip(steps, batch.transitions, strict=True):
        assert step.expert is not None
        assert np.array_equal(decompress_image(wire.image, wire.image_shape), step.observation["image"])
        assert (wire.episode_id, wire.index, wire.policy_version) == (
            step.episode_id,
            step.index,
            step.policy_version,
        )
        assert (wire.reward, wire.last, wire.recolor) == (
            step.reward,
            step.last,
            tuple(step.observation["recolor"]),
        )


def test_the_wire_collates_to_the_steps_own_tensors(steps: list[Step]) -> None:
    config = preset("tiny", recolor=True)
    sent = codec.decode(codec.encode(batch_from_steps("actor-1", 0, steps)), TransitionBatch)
    batch = collate(sent.transitions, sent.instructions, config)
    own = observation_tensors([s.observation for s in steps], image_size=128, recolor=True)
    for name in ("image", "target_image", "phase", "recolor"):
        assert torch.equal(getattr(batch.obs, name), getattr(own, name)), name
    for row, step in enumerate(steps):
        assert step.expert is not None
        for name, value in step.expert.action.items():
            assert getattr(batch.expert, name)[row].tolist() == np.asarray(value).tolist(), name
        assert torch.equal(batch.click_mask[row], torch.from_numpy(step.expert.click_mask))
        assert torch.equal(batch.release_mask[row], torch.from_numpy(step.expert.release_mask))
    sample = SampleBatch(sent.transitions, sent.instructions, 10, 20)
    again = collate(sample.transitions, sample.instructions, config)
    assert torch.equal(again.obs.target_image, batch.obs.target_image)


def test_the_empty_stack_sends_no_instruction_image(steps: list[Step]) -> None:
    blank = {**steps[0].observation, "target_image": np.zeros_like(steps[0].observation["target_image"])}
    transition, image = transition_from_step(dataclasses.replace(steps[0], observation=blank))
    assert transition.instruction == b"" and image is None
    batch = collate([transition], [], preset("tiny", recolor=True))
    assert batch.obs.target_image.abs().sum() == 0.0


def test_a_step_without_a_valid_label_is_refused(steps: list[Step]) -> None:
    with pytest.raises(ValueError, match="no valid expert label"):
        transition_from_step(dataclasses.replace(steps[0], expert=None))
    assert steps[0].expert is not None
    invalid = dataclasses.replace(steps[0].expert, valid=False)
    with pytest.raises(ValueError, match="no valid expert label"):
        transition_from_step(dataclasses.replace(steps[0], expert=invalid))
