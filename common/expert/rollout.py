"""Expert rollouts: drive an env with the expert (optionally mixing in random actions) and score it."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from common.env.break_and_make import BreakAndMakeEnv
from common.expert.expert import Expert
from common.expert.state import ExpertState
from common.metrics.scores import Scores, score


@dataclass(frozen=True)
class Episode:
    """Outcome of one rollout.

    Attributes:
        solved: ended with DONE and a perfect rebuild (F1a = 1 and AED = 0).
        gave_up: the expert declared the state beyond recovery (TERMINATE EARLY).
        steps: env steps taken.
        scores: the paper's metrics of the final scene against the target.
        label_seconds: time spent in Expert.label for each labelled state.
    """

    solved: bool
    gave_up: bool
    steps: int
    scores: Scores
    label_seconds: tuple[float, ...]


def rollout(
    env: BreakAndMakeEnv,
    index: int,
    seed: int = 0,
    random_share: float = 0.0,
    expert: Expert | None = None,
) -> Episode:
    """One episode on scene `index`; each step is random with probability random_share, else the expert's."""
    expert = expert or Expert()
    rng = np.random.default_rng([seed, index])
    env.action_space.seed(int(rng.integers(2**31)))
    env.reset(seed=seed, options={"index": index})
    timings: list[float] = []
    steps, terminated, truncated, gave_up = 0, False, False, False
    while not (terminated or truncated):
        start = time.perf_counter()
        label = expert.label(ExpertState.from_env(env), rng)
        timings.append(time.perf_counter() - start)
        if not label.valid:
            gave_up = True
            break
        action = env.action_space.sample() if rng.random() < random_share else label.action
        _, _, terminated, truncated, _ = env.step(action)
        steps += 1
    scores = score(env.scene.assembly(), env.target_assembly)
    solved = terminated and scores.f1a == 1.0 and scores.aed == 0.0
    return Episode(solved, gave_up, steps, scores, tuple(timings))
