"""Expert transitions of RC-2 without EGL, shared by the policy tests: as steps' pairs and on the wire."""

from __future__ import annotations

from typing import Any

import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.expert.state import ExpertLabel
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.transitions import batch_from_steps
from common.wire.messages import TransitionBatch
from tests.fakes import FakeRenderer

Transition = tuple[dict[str, Any], ExpertLabel]


@pytest.fixture(scope="session")
def steps() -> list[Step]:
    """12 expert steps: the whole of RC-2 test episode 0 (every mode but translate) and one more."""
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2")
    found = [
        s for seed in (0, 1) for s in run_episode(env, ExpertPolicy(), seed=seed, index=seed, episode_id=seed)
    ]
    env.close()
    assert all(step.expert is not None for step in found)
    return found[:12]


@pytest.fixture(scope="session")
def transitions(steps: list[Step]) -> list[Transition]:
    """The steps as (observation, expert label) pairs: what acting reads and the labels to compare."""
    return [(step.observation, step.expert) for step in steps]  # type: ignore[misc]


@pytest.fixture(scope="session")
def wire(steps: list[Step]) -> TransitionBatch:
    """The same steps as one TransitionBatch: what `collate` takes."""
    return batch_from_steps("policy-test", 0, steps)
