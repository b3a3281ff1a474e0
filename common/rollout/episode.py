"""run_episode: one env episode driven by a policy, labelled by the expert, as a stream of Step records."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from common.env.break_and_make import BreakAndMakeEnv
from common.expert.expert import Expert
from common.expert.state import ExpertLabel, ExpertState
from common.metrics.scores import Scores
from common.rollout.policy import Policy, PolicyInput
from common.rollout.seeding import episode_rng


@dataclass(frozen=True, eq=False)
class Step:
    """One transition: the state seen, the action taken in it, and the expert's label of that state.

    Attributes:
        episode_id: the caller's id of the episode.
        index: 0 for the first step of the episode.
        observation: the observation the action was chosen from.
        action: the action taken (the expert's or the policy's).
        expert: the expert's label of `observation`'s state (the supervision), or None when unlabelled.
        reward: the env's reward for the action.
        terminated: the action was a successful DONE.
        truncated: the env's time limits ended the episode.
        gave_up: the expert declared the state the action led to beyond recovery (TERMINATE EARLY),
            so the rollout ended the episode here.
        policy_version: the version of the policy that chose the action.
        expert_seconds: time the expert took to label `observation`'s state.
        info: the env's step info; the last step of an episode carries `scores`.
    """

    episode_id: int
    index: int
    observation: dict[str, Any]
    action: dict[str, Any]
    expert: ExpertLabel | None
    reward: float
    terminated: bool
    truncated: bool
    gave_up: bool
    policy_version: int
    expert_seconds: float
    info: dict[str, Any]

    @property
    def last(self) -> bool:
        """Whether the episode ends with this step."""
        return self.terminated or self.truncated or self.gave_up

    @property
    def scores(self) -> Scores | None:
        """The final prediction's metrics, on the last step only."""
        found = self.info.get("scores")
        return None if found is None else Scores(**found)


def _break_and_make(env: gym.Env[dict[str, Any], dict[str, Any]]) -> BreakAndMakeEnv:
    inner = env.unwrapped
    if not isinstance(inner, BreakAndMakeEnv):
        raise TypeError(f"run_episode needs a BreakAndMakeEnv, got {type(inner).__name__}")
    return inner


def run_episode(
    env: gym.Env[dict[str, Any], dict[str, Any]],
    policy: Policy,
    *,
    seed: int,
    index: int | None = None,
    expert: Expert | None = None,
    label: bool = True,
    episode_id: int = 0,
) -> Iterator[Step]:
    """Reset `env` with `seed` (scene `index`, or one drawn from the seed) and run it to its end.

    Every choice (expert draws, policy sampling, mixture coins) comes from `episode_rng(seed)`, so the
    same arguments give the same steps. With `label`, every state is labelled by the expert (the
    supervision, and what ExpertPolicy and Mixture act on), and the episode ends early when the
    expert gives up (paper: such episodes are cut); without, no expert runs (evaluation).

    Yields one Step per env step; the last one carries `info["scores"]`. An episode whose very first
    state the expert gives up on yields nothing (call `BreakAndMakeEnv.scores` for its score).
    """
    inner = _break_and_make(env)
    expert = expert or Expert()
    rng = episode_rng(seed)
    observation, _ = env.reset(seed=seed, options=None if index is None else {"index": index})

    def labelled() -> tuple[ExpertLabel | None, float]:
        if not label:
            return None, 0.0
        start = time.perf_counter()
        found = expert.label(ExpertState.from_env_state(inner.state()), rng)
        return found, time.perf_counter() - start

    current, seconds = labelled()
    if current is not None and not current.valid:
        return
    step_index = 0
    while True:
        (action,) = policy.act([PolicyInput(observation, current)], rng)
        next_observation, reward, terminated, truncated, info = env.step(action)
        gave_up = False
        following, following_seconds = None, 0.0
        if not (terminated or truncated):
            following, following_seconds = labelled()
            if following is not None and not following.valid:
                gave_up = True
                info = {**info, "scores": inner.scores().as_dict()}
        yield Step(
            episode_id=episode_id,
            index=step_index,
            observation=observation,
            action=action,
            expert=current,
            reward=float(reward),
            terminated=terminated,
            truncated=truncated,
            gave_up=gave_up,
            policy_version=policy.version,
            expert_seconds=seconds,
            info=info,
        )
        if terminated or truncated or gave_up:
            return
        observation, current, seconds = next_observation, following, following_seconds
        step_index += 1


@dataclass(frozen=True)
class Episode:
    """Outcome of one rollout.

    Attributes:
        solved: ended with DONE and a perfect rebuild (F1a = 1 and AED = 0).
        gave_up: the expert declared the state beyond recovery (TERMINATE EARLY).
        steps: env steps taken.
        scores: the paper's metrics of the final prediction (the env's `scores`).
        label_seconds: time spent in Expert.label for each state of the episode that was acted on.
    """

    solved: bool
    gave_up: bool
    steps: int
    scores: Scores
    label_seconds: tuple[float, ...]


def rollout(
    env: BreakAndMakeEnv,
    policy: Policy,
    *,
    seed: int,
    index: int | None = None,
    expert: Expert | None = None,
) -> Episode:
    """Run one labelled episode to its end and summarise it."""
    steps = list(run_episode(env, policy, seed=seed, index=index, expert=expert))
    if not steps:  # the expert gave up on the first state
        return Episode(False, True, 0, env.scores(), ())
    last = steps[-1]
    scores = last.scores
    assert scores is not None  # the last step always carries them
    solved = last.terminated and scores.f1a == 1.0 and scores.aed == 0.0
    return Episode(solved, last.gave_up, len(steps), scores, tuple(s.expert_seconds for s in steps))
