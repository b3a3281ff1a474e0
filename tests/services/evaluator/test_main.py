"""`instructionet evaluator` as a process behind a router: weights in, a report out, a log that replays."""

from __future__ import annotations

import re
import shutil
import subprocess
import threading
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path

import pytest
import torch
from prometheus_client.parser import text_string_to_metric_families

from cli import main
from common.policy.weights import WEIGHTS_MAX_BYTES
from common.telemetry.mcap_reader import EpisodeLogReader
from common.wire import topics
from common.wire.codec import decode, encode
from common.wire.messages import EvalReport, Weights
from common.wire.zenoh_bus import ZenohBus
from tests.helpers import command, fails, first_line, free_port, stop

RUN = "e2e"
METRICS = ("f1b", "f1e", "f1a", "aed")


@pytest.mark.slow
@pytest.mark.egl
def test_the_evaluator_reports_a_version_and_logs_episodes_that_replay(
    tmp_path: Path, weights_of: Callable[[int], Weights], capsys: pytest.CaptureFixture[str]
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = command("router", "--listen", endpoint)
    processes = [router]
    try:
        assert router.stdout is not None and "listening" in router.stdout.readline()
        folder, port = tmp_path / "eval", free_port()
        evaluator = command(
            *("evaluator", "--connect", endpoint, "--run", RUN, "--dir", str(folder), "--episodes", "1"),
            *("--status-every", "0.5", "--metrics-port", str(port)),
        )
        processes.append(evaluator)
        started = first_line(evaluator, re.escape("evaluator evaluator: run")).string
        assert "1 episodes (sampled, expert labels) every 1 versions" in started
        learner = ZenohBus(connect=[endpoint])
        reports: list[EvalReport] = []
        got = threading.Event()

        def on_report(key: str, payload: bytes) -> None:
            reports.append(decode(payload, EvalReport))
            got.set()

        learner.subscribe(topics.eval_reports(RUN), on_report)
        deadline = time.monotonic() + 20
        while not learner.matched(topics.weights(RUN)) and time.monotonic() < deadline:
            time.sleep(0.05)
        learner.publish(topics.weights(RUN), encode(weights_of(0), max_bytes=WEIGHTS_MAX_BYTES))
        assert got.wait(60), "no EvalReport within 60 s"
        (report,) = reports
        assert (report.learner_run_id, report.policy_version, report.episodes) == ("learner-test", 0, 1)

        header, row = (folder / "results.csv").read_text().splitlines()
        assert header.startswith("policy_version,learner_run_id,") and row.startswith(
            "0,learner-test,rc-2/test,1,"
        )
        path = folder / "mcap" / "eval-v000000.mcap"
        log = EpisodeLogReader(path)
        (episode,) = log.episodes
        assert all(step.label is not None for step in log.read(0, images=False).steps)  # the expert's
        assert {m: getattr(report, m) for m in METRICS} == pytest.approx(episode.scores, abs=1e-4)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as response:
            exposition = response.read()
        families = {f.name: f for f in text_string_to_metric_families(exposition.decode())}
        if shutil.which("promtool"):  # Debian's prometheus package
            checked = subprocess.run(["promtool", "check", "metrics"], input=exposition, capture_output=True)
            assert checked.returncode == 0, checked.stdout + checked.stderr
        assert families["inet_evaluator_evaluations"].samples[0].value == 1
        assert families["inet_evaluator_policy_version"].samples[0].value == 0
        received = families["inet_bus_received_messages"].samples
        assert any(s.name.endswith("_total") and s.labels["topic"] == "weights" and s.value for s in received)
        assert "evaluations, last version 0: f1b" in first_line(evaluator, re.escape("1 evaluations")).string
        learner.close()
        assert "stopped after 1 evaluations" in stop(evaluator)
        stop(router)

        assert main(["episode", "replay", str(path)]) == 0  # in process: one interpreter start less
        printed = capsys.readouterr().out
        scores = " ".join(f"{m} {episode.scores[m]:.3f}" for m in METRICS)
        assert f"episode 0: {episode.steps} steps, reproduced; {scores}" in printed
        assert "1 of 1 episodes reproduced" in printed
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--dir", "d"], "give the router with --connect"),
        (["--dir", "d", "--run", "a/b"], "--run: run name 'a/b'"),
        (["--dir", "d", "--episodes", "0"], "must be an integer in 1..100000"),
        (["--dir", "d", "--every", "0"], "must be an integer >= 1"),
        (["--dir", "d", "--preset", "nope"], "unknown training preset 'nope'"),
        (["--dir", "d", "--dataset", "rc-99"], "--dataset: unknown dataset 'rc-99'"),
        (["--dir", "d", "--status-every", "0"], "--status-every must be > 0"),
        (["--dir", "d", "--name", "a b"], "--name: evaluator name 'a b'"),
        (["--dir", "d", "--metrics-port", "70000"], "must be an integer in 0..65535"),
        (["--dir", "d", "--device", "tpu"], "invalid choice: 'tpu'"),
    ],
)
def test_bad_input_is_a_clear_error(
    args: list[str],
    expected: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("INET_CONNECT", raising=False)
    connect = [] if expected.startswith("give the router") else ["--connect", "tcp/127.0.0.1:1"]
    fails(["evaluator", *connect, *args], capsys, expected)


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_cuda_without_a_device_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    fails(["evaluator", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--device", "cuda"], capsys, "no CUDA")


def test_a_foreign_results_table_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    Path("d").mkdir()
    Path("d/results.csv").write_text("index,steps\n")
    fails(
        ["evaluator", "--connect", "tcp/127.0.0.1:1", "--dir", "d"], capsys, "not an evaluator results table"
    )
