"""Held-out evaluation: the policy alone on test episodes, scored by the env, as the paper's table."""

from __future__ import annotations

import csv
import math
import statistics
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.env.break_and_make import BreakAndMakeEnv
from common.render.protocol import SceneRenderer
from common.rollout.episode import EpisodeRun, Step
from common.rollout.policy import ExpertPolicy, Policy, PolicyInput

METRICS = ("f1b", "f1e", "f1a", "aed")


@dataclass(frozen=True)
class EpisodeResult:
    """One evaluation episode: scene index, steps, how it ended, and the env's final scores."""

    index: int
    steps: int
    terminated: bool
    truncated: bool
    scores: dict[str, float]


class ExpertBreaksPolicyMakes:
    """The appendix variant: the expert disassembles and makes the instruction stack, `make` rebuilds."""

    def __init__(self, make: Policy) -> None:
        self.make = make
        self.expert = ExpertPolicy()

    @property
    def version(self) -> int:
        """The rebuilding policy's version."""
        return self.make.version

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """The expert's action in the break phase, the policy's in the make phase."""
        return [
            (self.expert if item.observation["phase"] == 0 else self.make).act([item], rng)[0]
            for item in batch
        ]


def evaluate(
    policy: Policy,
    *,
    dataset: str,
    episodes: int,
    expert_instructions: bool = False,
    env_options: dict[str, Any] | None = None,
    renderer: SceneRenderer | None = None,
    on_episode: Callable[[int, list[Step], dict[str, Any]], None] | None = None,
    label: bool = False,
) -> list[EpisodeResult]:
    """Test scenes 0..episodes-1, episode i reset with seed i; the policy acts alone.

    With `expert_instructions` the expert plays the break phase (labels are computed only for that),
    and an expert that would give up in the make phase does not end the episode. `on_episode(i,
    steps, final_observation)` sees each episode's steps and the observation after its last step
    (the evaluator logs them to MCAP, the final observation as the log's last frame). With `label`
    the expert labels every state too, for the log; the policy still acts alone (argmax scores are the
    same; the expert draws from the episode's generator, so sampled heads draw differently).
    """
    env = BreakAndMakeEnv(renderer=renderer, dataset=dataset, split="test", **(env_options or {}))
    actor: Policy = ExpertBreaksPolicyMakes(policy) if expert_instructions else policy
    results = []
    try:
        for index in range(episodes):
            # run_episode's core, driven here to keep the observation after the last step.
            run = EpisodeRun(
                env, seed=index, index=index, label=label or expert_instructions, stop_on_give_up=False
            )
            steps = []
            while not run.ended:
                (action,) = actor.act([run.input()], run.rng)
                steps.append(run.advance(action, actor.version))
            if on_episode is not None:
                on_episode(index, steps, run.observation)
            last = steps[-1]
            assert last.scores is not None  # the env scores the step that ends an episode
            results.append(
                EpisodeResult(index, len(steps), last.terminated, last.truncated, last.scores.as_dict())
            )
    finally:
        env.close()
    return results


def table(results: Sequence[EpisodeResult]) -> dict[str, float]:
    """The paper's table row: the mean of each metric over episodes, and the episode count."""
    row = {name: round(statistics.fmean(r.scores[name] for r in results), 4) for name in METRICS}
    return {**row, "episodes": len(results)}


def intervals(results: Sequence[EpisodeResult], level: float = 0.95) -> dict[str, list[float]]:
    """Per metric, the Student-t interval of its mean over episodes: `<metric>_ci95` -> [low, high].

    Episodes are few (tens), so the interval is t's, not the normal's. One episode has no spread to
    measure: its interval is [score, score], which says nothing about the mean (run more episodes).
    """
    from scipy import stats

    found = {}
    for name in METRICS:
        values = [r.scores[name] for r in results]
        mean = statistics.fmean(values)
        half = 0.0
        if len(values) > 1:
            spread = statistics.stdev(values) / math.sqrt(len(values))
            half = float(stats.t.ppf(0.5 + level / 2, len(values) - 1)) * spread
        found[f"{name}_ci{round(100 * level)}"] = [round(mean - half, 4), round(mean + half, 4)]
    return found


def endings(results: Sequence[EpisodeResult]) -> dict[str, int]:
    """How the episodes ended: by the agent's own end of the make phase, or by truncation."""
    return {
        "ended_by_agent": sum(r.terminated for r in results),
        "truncated": sum(r.truncated for r in results),
    }


def write_csv(results: Sequence[EpisodeResult], path: str | Path) -> None:
    """One row per episode: index, steps, terminated, truncated, and the four metrics."""
    with open(path, "w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["index", "steps", "terminated", "truncated", *METRICS])
        for r in results:
            writer.writerow(
                [r.index, r.steps, int(r.terminated), int(r.truncated), *(r.scores[m] for m in METRICS)]
            )
