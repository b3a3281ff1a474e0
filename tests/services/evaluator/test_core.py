"""EvaluatorCore: a results row per evaluation, an MCAP log that reads back and replays, the right report."""

from __future__ import annotations

import json
import logging
import subprocess
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest
from mcap.reader import make_reader

from common.errors import WireError
from common.telemetry import channels
from common.telemetry.mcap_reader import EpisodeLogReader
from common.telemetry.replay import replay_episodes
from common.train.config import train_preset
from common.wire.messages import Weights
from services.evaluator.core import RESULT_FIELDS, EvaluationCancelled, EvaluatorCore, ResultsError
from tests.fakes import FakeRenderer

CONFIG = train_preset("rc2-cpu", env={"max_steps": 4})  # short episodes whatever the untrained policy does


def _core(folder: Path, episodes: int = 2) -> EvaluatorCore:
    return EvaluatorCore(
        CONFIG, folder, episodes=episodes, renderer=FakeRenderer(), preset="rc2-cpu", run="t"
    )


def _rows(folder: Path) -> list[list[str]]:
    return [line.split(",") for line in (folder / "results.csv").read_text().splitlines()]


def test_an_evaluation_reports_appends_a_row_and_logs_replayable_episodes(
    tmp_path: Path, weights_of: Callable[[int], Weights]
) -> None:
    core = _core(tmp_path)
    assert core.last_version is None and not (tmp_path / "results.csv").exists()
    report = core.evaluate(weights_of(3))
    assert (report.learner_run_id, report.policy_version, report.dataset, report.episodes) == (
        "learner-test",
        3,
        "rc-2/test",
        2,
    )
    header, row = _rows(tmp_path)
    assert tuple(header) == RESULT_FIELDS
    values = dict(zip(header, row, strict=True))
    assert values["policy_version"] == "3" and values["learner_run_id"] == "learner-test"
    assert values["dataset"] == "rc-2/test" and values["episodes"] == "2"
    assert [float(values[m]) for m in ("f1b", "f1e", "f1a", "aed")] == [
        report.f1b,
        report.f1e,
        report.f1a,
        report.aed,
    ]
    assert float(values["seconds"]) > 0 and float(values["unix_time"]) > 1.7e9

    path = tmp_path / "mcap" / "eval-v000003.mcap"
    assert core.mcap_path(3) == path and sorted(p.name for p in path.parent.iterdir()) == [path.name]
    with open(path, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    logged = {c.topic: (c.message_encoding, summary.schemas[c.schema_id]) for c in summary.channels.values()}
    assert set(logged) == {spec.topic for spec in channels.CHANNELS}
    for spec in channels.CHANNELS:
        encoding, schema = logged[spec.topic]
        assert (encoding, schema.encoding, schema.name) == ("json", "jsonschema", spec.schema_name)
        assert json.loads(schema.data) == spec.schema
    assert logged["/observation"][1].name == "foxglove.CompressedImage"

    log = EpisodeLogReader(path)
    run = log.run
    assert run["policy_version"] == 3 and run["learner_run_id"] == "learner-test"
    assert run["run_id"] == f"{core.run_id}-v000003" and run["run"] == "t" and run["seed"] == 0
    assert run["dataset"] == "rc-2" and run["scene_ids"] == [0, 1] and run["episodes"] == 2
    assert run["config"] == CONFIG.as_dict() and run["preset"] == "rc2-cpu"
    assert run["sample"] is False and run["labels"] is True
    assert run["policy_config"] == json.loads(weights_of(3).config)
    assert [e.seed for e in log.episodes] == [0, 1] and all(e.policy_version == 3 for e in log.episodes)
    assert all(e.frames == e.steps + 1 for e in log.episodes)  # the final frame, as telemetry.md says
    means = {m: sum(e.scores[m] for e in log.episodes) / 2 for m in ("f1b", "f1e", "f1a", "aed")}
    assert means == pytest.approx({m: getattr(report, m) for m in means}, abs=1e-4)
    recorded = [log.read(e.episode_index, images=False) for e in log.episodes]
    assert all(step.label is not None for episode in recorded for step in episode.steps)  # expert labels
    assert all(r.reproduced for r in replay_episodes(recorded, renderer=FakeRenderer()))


def test_rows_are_appended_across_restarts_and_never_rewritten(
    tmp_path: Path, weights_of: Callable[[int], Weights]
) -> None:
    core = _core(tmp_path, episodes=1)
    core.evaluate(weights_of(0))
    core.evaluate(weights_of(4))
    before = (tmp_path / "results.csv").read_bytes()
    restarted = _core(tmp_path, episodes=1)
    assert restarted.last_version == 4
    restarted.evaluate(weights_of(9))
    after = (tmp_path / "results.csv").read_bytes()
    assert after.startswith(before)
    assert [r[0] for r in _rows(tmp_path)] == ["policy_version", "0", "4", "9"]


def test_a_torn_last_row_is_cut_and_a_foreign_table_refused(tmp_path: Path) -> None:
    header = ",".join(RESULT_FIELDS)
    (tmp_path / "results.csv").write_text(f"{header}\n2,l,rc-2/test,1,0,0,0,4,1.0,1.0\n5,l,rc-2/te")
    assert _core(tmp_path).last_version == 2
    assert (tmp_path / "results.csv").read_text().endswith(",1.0,1.0\n")
    (tmp_path / "results.csv").write_text("index,steps\n1,2\n")
    with pytest.raises(ResultsError, match="not an evaluator results table"):
        _core(tmp_path)
    (tmp_path / "results.csv").write_text(f"{header}\nseven,l\n")
    with pytest.raises(ResultsError, match="no policy version: 'seven,l'"):
        _core(tmp_path)


def test_a_stopped_or_failed_evaluation_writes_nothing(
    tmp_path: Path, weights_of: Callable[[int], Weights]
) -> None:
    core = _core(tmp_path)
    with pytest.raises(EvaluationCancelled, match="after 1 of 2 episodes"):
        core.evaluate(weights_of(1), stop=lambda: True)
    broken = replace(weights_of(2), config='{"blocks": "many"}')
    with pytest.raises(WireError, match="bad_field"):
        core.evaluate(broken)
    missing = replace(weights_of(2), tensors={})
    with pytest.raises(WireError, match="do not fit the model"):
        core.evaluate(missing)
    assert not (tmp_path / "results.csv").exists()  # it appears with its first row
    assert list((tmp_path / "mcap").iterdir()) == []  # no file, not even a temporary one
    assert core.evaluate(weights_of(2)).policy_version == 2  # and the core still evaluates


def test_a_restart_removes_the_partial_log_of_a_killed_evaluator(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    dead = subprocess.Popen(["true"])
    dead.wait()
    partial = tmp_path / "mcap" / f".eval-v000003.mcap.{dead.pid}.tmp"
    partial.parent.mkdir()
    partial.write_bytes(b"\x89MCAP0\r\n")  # cut off after the magic
    with caplog.at_level(logging.WARNING):
        _core(tmp_path)
    assert not partial.exists() and "partial log of an evaluator that was killed" in caplog.text


def test_episodes_must_be_positive(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        _core(tmp_path, episodes=0)
