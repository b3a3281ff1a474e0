"""Replay: logged episodes re-simulate to the same step results and scores; a changed action is caught."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from common.errors import EpisodeLogError
from common.telemetry.mcap_reader import EpisodeLogReader, RecordedEpisode
from common.telemetry.replay import replay_episodes
from tests.fakes import FakeRenderer


def _episodes(path: Path) -> list[RecordedEpisode]:
    log = EpisodeLogReader(path)
    return [log.read(e.episode_index, images=False) for e in log.episodes]


@pytest.mark.parametrize("log", ["expert_log", "mixed_log"])
def test_every_logged_episode_reproduces(log: str, request: pytest.FixtureRequest) -> None:
    episodes = _episodes(request.getfixturevalue(log))
    results = list(replay_episodes(episodes, renderer=FakeRenderer()))
    assert [r.difference for r in results] == [""] * len(episodes)
    assert all(r.reproduced for r in results)
    assert [r.scores for r in results] == [e.entry.scores for e in episodes]
    assert [r.steps for r in results] == [e.entry.steps for e in episodes]


def test_a_changed_action_is_a_difference_at_its_step(expert_log: Path) -> None:
    episode = _episodes(expert_log)[0]
    first = episode.steps[0]  # a successful disassemble; clicking the corner hits no snap
    tampered = dataclasses.replace(first, action={**first.action, "click": np.array([0, 0])})
    changed = dataclasses.replace(episode, steps=(tampered, *episode.steps[1:]))
    (result,) = replay_episodes([changed], renderer=FakeRenderer())
    assert not result.reproduced and result.steps == 1
    assert result.difference == "step 0: code 'no_snap', recorded 'ok'"


def test_changed_scores_are_a_difference(expert_log: Path) -> None:
    episode = _episodes(expert_log)[0]
    entry = dataclasses.replace(episode.entry, scores={**episode.entry.scores, "f1a": 0.5})
    (result,) = replay_episodes([dataclasses.replace(episode, entry=entry)], renderer=FakeRenderer())
    assert result.difference == "final scores: f1a 1.0, recorded 0.5"


def test_a_record_longer_than_its_episode_is_a_difference(expert_log: Path) -> None:
    episode = _episodes(expert_log)[0]
    longer = dataclasses.replace(episode, steps=(*episode.steps, episode.steps[-1]))
    (result,) = replay_episodes([longer], renderer=FakeRenderer())
    assert result.difference == f"the episode ended before step {len(episode.steps)}"


def test_env_options_that_build_no_env_are_an_episode_log_error(expert_log: Path) -> None:
    episode = _episodes(expert_log)[0]
    entry = dataclasses.replace(episode.entry, env={**episode.entry.env, "split": "holdout"})
    with pytest.raises(EpisodeLogError, match="episode 0: its env options cannot build an env: split"):
        list(replay_episodes([dataclasses.replace(episode, entry=entry)], renderer=FakeRenderer()))
