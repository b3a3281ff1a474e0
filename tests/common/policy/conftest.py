"""Expert transitions of RC-2 without EGL, shared by the policy tests."""

from __future__ import annotations

from typing import Any

import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.expert.state import ExpertLabel
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy
from tests.fakes import FakeRenderer

Transition = tuple[dict[str, Any], ExpertLabel]


@pytest.fixture(scope="session")
def transitions() -> list[Transition]:
    """12 expert transitions: the whole of RC-2 test episode 0 (every mode but translate) and one more."""
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2")
    found: list[Transition] = []
    for seed in (0, 1):
        for step in run_episode(env, ExpertPolicy(), seed=seed, index=seed):
            assert step.expert is not None
            found.append((step.observation, step.expert))
    env.close()
    return found[:12]
