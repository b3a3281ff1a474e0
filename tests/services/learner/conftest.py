"""Shared learner test material: real labelled transitions, sample batches of them, one torch thread."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import replace

import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy
from common.wire.convert import batch_from_steps
from common.wire.messages import SampleBatch, TransitionBatch
from tests.fakes import FakeRenderer


@pytest.fixture(autouse=True)
def one_thread() -> Iterator[None]:
    """One torch thread: on the shared 2-core machine more threads only make the tiny model slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def transitions() -> TransitionBatch:
    """The expert's steps of two RC-2 episodes as one batch, acted by policy version 0."""
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    steps = [s for i in range(2) for s in run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)]
    env.close()
    return batch_from_steps("actor-test", 0, steps)


Sampler = Callable[..., SampleBatch]


@pytest.fixture(scope="session")
def sample(transitions: TransitionBatch) -> Sampler:
    """Draws `count` of the transitions from `start` as a replay's SampleBatch, acted by `acted_by`."""

    def draw(count: int, start: int = 0, acted_by: int = 0) -> SampleBatch:
        chosen = tuple(
            replace(t, policy_version=acted_by) for t in transitions.transitions[start : start + count]
        )
        needed = {(t.episode_id, t.instruction) for t in chosen}
        images = tuple(i for i in transitions.instructions if (i.episode_id, i.digest) in needed)
        held = len(transitions.transitions)
        return SampleBatch(chosen, images, held, held)

    return draw
