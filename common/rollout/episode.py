"""run_episode: one env episode driven by a policy, labelled by the expert, as a stream of Step records."""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym

from common.env.break_and_make import BreakAndMakeEnv
from common.env.seeding import episode_rng
from common.expert.expert import Expert
from common.expert.state import ExpertLabel, ExpertState
from common.metrics.scores import Scores
from common.rollout.policy import Policy, PolicyInput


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


class EpisodeRun:
    """One episode in progress: the state the next action is chosen in, and how to take it.

    `run_episode` drives one of these with a policy; `common.rollout.pool.EnvPool` drives many with
    one batched act() per tick. Starting it resets the env with `seed` (scene `index`, or one the
    seed draws); the expert's draws come from `episode_rng(seed)`, so an episode is reproduced by its
    seed and actions alone.
    """

    def __init__(
        self,
        env: gym.Env[dict[str, Any], dict[str, Any]],
        *,
        seed: int,
        index: int | None = None,
        expert: Expert | None = None,
        label: bool = True,
        episode_id: int = 0,
        stop_on_give_up: bool = True,
    ) -> None:
        self.env = env
        self._inner = _break_and_make(env)
        self.seed = seed
        self.episode_id = episode_id
        self.rng = episode_rng(seed)
        self._expert = expert or Expert()
        self._label = label
        self._stop_on_give_up = stop_on_give_up
        self.observation, _ = env.reset(seed=seed, options=None if index is None else {"index": index})
        self.index = 0
        self.actions: list[dict[str, Any]] = []
        """The actions taken so far: with the seed, all it takes to reproduce the episode."""
        self.expert, self._seconds = self._labelled()
        self.ended = stop_on_give_up and self.expert is not None and not self.expert.valid
        """No action can be taken: the episode ended, or the expert gave up on its very first state."""

    def _labelled(self) -> tuple[ExpertLabel | None, float]:
        if not self._label:
            return None, 0.0
        start = time.perf_counter()
        found = self._expert.label(ExpertState.from_env_state(self._inner.state()), self.rng)
        return found, time.perf_counter() - start

    def input(self) -> PolicyInput:
        """What a policy chooses the next action from."""
        return PolicyInput(self.observation, self.expert)

    def advance(self, action: dict[str, Any], policy_version: int) -> Step:
        """Take `action` in the current state; the Step records it with the state and its label."""
        if self.ended:
            raise RuntimeError("the episode has ended")
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.actions.append(action)
        following, seconds, gave_up = None, 0.0, False
        if not (terminated or truncated):
            following, seconds = self._labelled()
            if self._stop_on_give_up and following is not None and not following.valid:
                gave_up = True
                info = {**info, "scores": self._inner.scores().as_dict()}
        step = Step(
            episode_id=self.episode_id,
            index=self.index,
            observation=self.observation,
            action=action,
            expert=self.expert,
            reward=float(reward),
            terminated=terminated,
            truncated=truncated,
            gave_up=gave_up,
            policy_version=policy_version,
            expert_seconds=self._seconds,
            info=info,
        )
        self.observation, self.expert, self._seconds = observation, following, seconds
        self.index += 1
        self.ended = step.last
        return step


def run_episode(
    env: gym.Env[dict[str, Any], dict[str, Any]],
    policy: Policy,
    *,
    seed: int,
    index: int | None = None,
    expert: Expert | None = None,
    label: bool = True,
    episode_id: int = 0,
    stop_on_give_up: bool = True,
) -> Iterator[Step]:
    """Reset `env` with `seed` (scene `index`, or one drawn from the seed) and run it to its end.

    Every choice (expert draws, policy sampling, mixture coins) comes from `episode_rng(seed)`, so the
    same arguments give the same steps. With `label`, every state is labelled by the expert (the
    supervision, and what ExpertPolicy and Mixture act on), and the episode ends early when the
    expert gives up (paper: such episodes are cut) unless `stop_on_give_up` is False (an evaluation
    whose break phase the expert plays); without `label`, no expert runs (evaluation).

    Yields one Step per env step; the last one carries `info["scores"]`. An episode whose very first
    state the expert gives up on yields nothing (call `BreakAndMakeEnv.scores` for its score).
    """
    run = EpisodeRun(
        env,
        seed=seed,
        index=index,
        expert=expert,
        label=label,
        episode_id=episode_id,
        stop_on_give_up=stop_on_give_up,
    )
    while not run.ended:
        (action,) = policy.act([run.input()], run.rng)
        yield run.advance(action, policy.version)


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
