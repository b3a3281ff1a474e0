"""EnvPool: K envs per tick, episodes restarted as they end, deterministic, and restored exactly."""

from __future__ import annotations

import numpy as np

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Step
from common.rollout.policy import Mixture, RandomPolicy
from common.rollout.pool import EnvPool, episode_seed
from tests.fakes import FakeRenderer


def _envs(k: int) -> list[BreakAndMakeEnv]:
    return [BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2") for _ in range(k)]


def _trace(steps: list[Step]) -> list[tuple[int, int, int, str]]:
    return [(s.episode_id, s.index, int(s.action["mode"]), str(s.info["code"])) for s in steps]


def test_every_tick_steps_every_env_and_restarts_ended_episodes() -> None:
    envs = _envs(3)
    pool = EnvPool(envs, seed=1)
    policy = Mixture(0.75, RandomPolicy(envs[0].action_space))
    steps = [s for _ in range(60) for s in pool.tick(policy)]
    assert len(steps) == 180
    episodes: dict[int, list[int]] = {}
    for step in steps:
        episodes.setdefault(step.episode_id, []).append(step.index)
    finished = [e for e in episodes if any(s.episode_id == e and s.last for s in steps)]
    assert len(finished) >= 3  # rc-2 episodes end within 60 steps
    for indices in episodes.values():
        assert indices == list(range(len(indices)))  # each episode's steps in order, none lost
    assert all(s.expert is not None and s.expert.valid for s in steps)


def test_the_pool_is_deterministic_for_a_seed() -> None:
    a, b = _envs(2), _envs(2)
    policy_a, policy_b = (Mixture(0.5, RandomPolicy(e[0].action_space)) for e in (a, b))
    pool_a, pool_b = EnvPool(a, seed=4), EnvPool(b, seed=4)
    for _ in range(30):
        assert _trace(pool_a.tick(policy_a)) == _trace(pool_b.tick(policy_b))


def test_restore_continues_exactly() -> None:
    envs, policy_envs = _envs(2), _envs(2)
    policy = Mixture(0.5, RandomPolicy(envs[0].action_space))
    pool = EnvPool(envs, seed=7)
    for _ in range(13):
        pool.tick(policy)
    state = pool.state()
    expected = [_trace(pool.tick(policy)) for _ in range(20)]
    fresh = EnvPool(policy_envs, seed=7)
    fresh.restore(state)
    assert [_trace(fresh.tick(policy)) for _ in range(20)] == expected
    for a, b in zip(pool.runs, fresh.runs, strict=True):
        np.testing.assert_array_equal(a.observation["image"], b.observation["image"])


def test_episode_seeds_are_distinct_and_stable() -> None:
    seeds = {episode_seed(3, i) for i in range(1000)}
    assert len(seeds) == 1000 and episode_seed(3, 5) == episode_seed(3, 5) != episode_seed(4, 5)
