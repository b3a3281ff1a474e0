"""ExpertWrapper: labels in info on reset and step, optional truncation when the expert gives up."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import common.env  # noqa: F401  (registers the env id)
from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Mode
from common.expert.state import ExpertLabel
from common.expert.wrapper import ExpertWrapper

pytestmark = pytest.mark.egl


def test_labels_arrive_in_info_and_solve_the_episode() -> None:
    env = ExpertWrapper(gym.make("InstructioNet/BreakAndMake-v0", dataset="rc-2", split="test"))
    obs, info = env.reset(seed=1)
    steps = 0
    while True:
        label = info["expert"]
        assert isinstance(label, ExpertLabel) and label.valid
        assert label.click_mask.shape == obs["image"].shape[:2]
        obs, _, terminated, truncated, info = env.step(label.action)
        steps += 1
        if terminated or truncated:
            break
    assert terminated and label.kind == "done"
    env.close()


def test_truncates_when_the_expert_gives_up() -> None:
    env = ExpertWrapper(BreakAndMakeEnv(dataset="rc-4", split="test"), truncate_invalid=True)
    _, info = env.reset(seed=0, options={"index": 0})
    # Switching phase at once leaves 4 bricks to rebuild from one instruction: beyond recovery.
    phase = dict(info["expert"].action, mode=int(Mode.PHASE))
    _, _, terminated, truncated, info = env.step(phase)
    assert not info["expert"].valid and truncated and not terminated
    env.close()


def test_same_reset_seed_gives_the_same_labels() -> None:
    runs = []
    for _ in range(2):
        env = ExpertWrapper(BreakAndMakeEnv(dataset="rc-4", split="test"))
        _, info = env.reset(seed=5)
        clicks = []
        for _ in range(6):
            clicks.append(np.asarray(info["expert"].action["click"]).tolist())
            _, _, _, _, info = env.step(info["expert"].action)
        runs.append(clicks)
        env.close()
    assert runs[0] == runs[1]


def test_rejects_other_envs() -> None:
    with pytest.raises(TypeError, match="BreakAndMakeEnv"):
        ExpertWrapper(gym.make("CartPole-v1"))
