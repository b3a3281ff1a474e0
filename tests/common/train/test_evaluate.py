"""Evaluation: the policy alone (or after the expert's break phase) on test scenes, scored by the env."""

from __future__ import annotations

import csv
from pathlib import Path

import torch

from common.policy.act import LearnedPolicy
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.rollout.policy import ExpertPolicy
from common.train.evaluate import EpisodeResult, endings, evaluate, intervals, table, write_csv
from tests.fakes import FakeRenderer


def _untrained() -> LearnedPolicy:
    torch.manual_seed(0)
    return LearnedPolicy(InstructioNet(preset("tiny")), sample=False)


def test_the_expert_alone_scores_perfectly() -> None:
    results = evaluate(
        ExpertPolicy(), dataset="rc-2", episodes=3, expert_instructions=True, renderer=FakeRenderer()
    )
    assert table(results) == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0, "episodes": 3}


def test_an_untrained_policy_is_scored_and_written(tmp_path: Path) -> None:
    results = evaluate(
        _untrained(), dataset="rc-2", episodes=2, env_options={"max_steps": 40}, renderer=FakeRenderer()
    )
    assert [r.index for r in results] == [0, 1]
    assert all(r.terminated or r.truncated for r in results)
    row = table(results)
    assert 0.0 <= row["f1a"] < 1.0 and row["episodes"] == 2
    write_csv(results, tmp_path / "eval.csv")
    rows = list(csv.DictReader(open(tmp_path / "eval.csv", encoding="utf-8")))
    assert [r["index"] for r in rows] == ["0", "1"] and set(rows[0]) >= {"f1b", "f1e", "f1a", "aed", "steps"}


def test_expert_instructions_let_the_expert_break_and_the_policy_make() -> None:
    results = evaluate(
        _untrained(),
        dataset="rc-2",
        episodes=1,
        expert_instructions=True,
        env_options={"max_steps": 60},
        renderer=FakeRenderer(),
    )
    assert results[0].steps > 4  # the expert's break phase ran (2 bricks: removals, pushes, phase)


def _results(scores: list[float], terminated: list[bool]) -> list[EpisodeResult]:
    return [
        EpisodeResult(i, 10, done, not done, {"f1b": s, "f1e": s, "f1a": s, "aed": 1 - s})
        for i, (s, done) in enumerate(zip(scores, terminated, strict=True))
    ]


def test_intervals_are_students_t_around_each_mean() -> None:
    results = _results([0.2, 0.4, 0.6, 0.8], [True, True, False, True])
    found = intervals(results)
    # mean 0.5, sd 0.25820, t(0.975, 3) = 3.18245: half-width 0.41085
    assert found["f1b_ci95"] == [0.0891, 0.9109] and found["aed_ci95"] == [0.0891, 0.9109]
    assert set(found) == {"f1b_ci95", "f1e_ci95", "f1a_ci95", "aed_ci95"}
    assert intervals(_results([0.3], [True]))["f1a_ci95"] == [0.3, 0.3]
    assert endings(results) == {"ended_by_agent": 3, "truncated": 1}
