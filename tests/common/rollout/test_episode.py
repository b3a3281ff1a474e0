"""run_episode: Step records, one seeding rule, early end when the expert gives up, scores at the end."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.env.seeding import episode_rng
from common.env.spaces import Mode, blank_action
from common.expert.wrapper import ExpertWrapper
from common.rollout.episode import rollout, run_episode
from common.rollout.policy import ExpertPolicy, Mixture, RandomPolicy
from tests.fakes import FakeRenderer


@pytest.fixture
def env() -> Iterator[BreakAndMakeEnv]:
    environment = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    yield environment
    environment.close()


def test_the_expert_alone_rebuilds_exactly_without_egl(env: BreakAndMakeEnv) -> None:
    steps = list(run_episode(env, ExpertPolicy(), seed=4, index=4, episode_id=9))
    assert [s.index for s in steps] == list(range(len(steps)))
    assert all(s.episode_id == 9 and s.policy_version == 0 for s in steps)
    assert all(s.action == s.expert.action for s in steps if s.expert is not None)
    last = steps[-1]
    assert last.terminated and not last.gave_up and last.action["mode"] == Mode.DONE
    assert last.scores is not None and last.scores.as_dict() == {
        "f1b": 1.0,
        "f1e": 1.0,
        "f1a": 1.0,
        "aed": 0.0,
    }
    assert all(s.scores is None for s in steps[:-1])


def test_steps_are_reproducible_for_a_seed(env: BreakAndMakeEnv) -> None:
    mixture = Mixture(0.5, RandomPolicy(env.action_space))

    def trace() -> list[tuple[int, tuple[int, ...], str]]:
        return [
            (s.action["mode"], tuple(np.asarray(s.action["click"]).tolist()), str(s.info["code"]))
            for s in run_episode(env, mixture, seed=11, index=3)
        ]

    assert trace() == trace()


def test_observation_is_the_state_the_action_was_chosen_in(env: BreakAndMakeEnv) -> None:
    steps = list(run_episode(env, ExpertPolicy(), seed=1, index=1))
    obs, _ = env.reset(seed=1, options={"index": 1})
    np.testing.assert_array_equal(steps[0].observation["image"], obs["image"])
    for before, after in zip(steps, steps[1:], strict=False):
        assert after.observation is not before.observation


def test_an_episode_ends_early_when_the_expert_gives_up(env: BreakAndMakeEnv) -> None:
    """Two bricks removed without a push: the expert cannot tell the order any more (TERMINATE EARLY)."""

    class RemoveWithoutPush:
        version = 3

        def act(self, batch, rng):  # type: ignore[no-untyped-def]
            (item,) = batch
            if item.expert.kind == "push":  # skip the expert's push, take the next removal instead
                return [blank_action(Mode.POP)]
            return [dict(item.expert.action)]

    episode = list(run_episode(env, RemoveWithoutPush(), seed=0, index=0))
    last = episode[-1]
    assert last.gave_up and not last.terminated and not last.truncated
    assert last.policy_version == 3
    assert last.scores is not None and last.scores == env.scores()


def test_unlabelled_rollouts_run_no_expert(env: BreakAndMakeEnv) -> None:
    steps = list(run_episode(env, RandomPolicy(env.action_space), seed=2, index=0, label=False))
    assert all(s.expert is None and s.expert_seconds == 0.0 for s in steps)
    assert steps[-1].terminated or steps[-1].truncated


def test_rollout_summary(env: BreakAndMakeEnv) -> None:
    episode = rollout(env, ExpertPolicy(), seed=0, index=0)
    assert episode.solved and not episode.gave_up
    assert episode.steps == len(episode.label_seconds) and all(t > 0 for t in episode.label_seconds)


def test_the_wrapper_labels_with_the_same_seeding_rule(env: BreakAndMakeEnv) -> None:
    wrapped = ExpertWrapper(env)
    _, info = wrapped.reset(seed=5, options={"index": 2})
    first = next(run_episode(env, ExpertPolicy(), seed=5, index=2))
    assert first.expert is not None
    np.testing.assert_array_equal(info["expert"].action["click"], first.expert.action["click"])
    assert info["expert"].kind == first.expert.kind
    assert episode_rng(5).integers(1 << 30) == episode_rng(5).integers(1 << 30)


def test_run_episode_needs_a_break_and_make_env() -> None:
    import gymnasium as gym

    with pytest.raises(TypeError, match="BreakAndMakeEnv"):
        next(run_episode(gym.make("CartPole-v1"), ExpertPolicy(), seed=0))
