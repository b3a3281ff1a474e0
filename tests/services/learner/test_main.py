"""`instructionet learner` as a process behind a router, with the replay: versions survive kill -9."""

from __future__ import annotations

import re
import shutil
import signal
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import pytest
import torch
from prometheus_client.parser import text_string_to_metric_families

from common.policy.weights import WEIGHTS_MAX_BYTES
from common.train import checkpoint
from common.train.config import train_preset
from common.wire import topics
from common.wire.codec import decode, encode
from common.wire.messages import TransitionBatch, Weights, WeightsAnnouncement
from common.wire.zenoh_bus import ZenohBus
from tests.helpers import command, fails, first_line, free_port, stop

RUN = "learner-e2e"


@pytest.mark.slow
def test_versions_stay_monotonic_when_the_learner_is_killed_and_restarted(
    tmp_path: Path, labelled_batch: TransitionBatch
) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = command("router", "--listen", endpoint)
    processes = [router]
    try:
        assert router.stdout is not None and "listening" in router.stdout.readline()
        feeder = ZenohBus(connect=[endpoint])
        announced: list[WeightsAnnouncement] = []
        lock = threading.Lock()

        def on_announce(key: str, payload: bytes) -> None:
            with lock:
                announced.append(decode(payload, WeightsAnnouncement))

        feeder.subscribe(topics.weights_announce(RUN), on_announce)
        common = ["--connect", endpoint, "--run", RUN, "--metrics-port", "0"]
        replay = command("replay", *common, "--dir", str(tmp_path / "replay"), "--min-size", "1")
        learner_args = [
            "learner",
            *common,
            "--dir",
            str(tmp_path / "learner"),
            "--device",
            "cpu",
            "--publish-every",
            "1",
            "--checkpoint-every",
            "2",
            "--threads",
            "1",
            "--batch-size",
            "4",
        ]
        learner = command(*learner_args)  # starts while the replay does: both import for seconds
        processes += [replay, learner]
        first_line(replay, re.escape("0 transitions restored"))
        deadline = time.monotonic() + 20
        while not feeder.matched(topics.transitions(RUN)) and time.monotonic() < deadline:
            time.sleep(0.05)
        feeder.publish(topics.transitions(RUN), encode(labelled_batch))
        assert "fresh, policy version 0" in first_line(learner, re.escape("learner learner: run")).string

        def versions(run_id: str | None = None) -> list[int]:
            with lock:
                return [a.policy_version for a in announced if run_id in (None, a.learner_run_id)]

        deadline = time.monotonic() + 60
        while len(versions()) < 2 or not (tmp_path / "learner" / "checkpoint.pt").exists():
            assert time.monotonic() < deadline and learner.poll() is None, versions()
            time.sleep(0.05)
        learner.send_signal(signal.SIGKILL)
        learner.wait(10)
        first_run = announced[0].learner_run_id
        seen = versions(first_run)
        assert seen == list(range(len(seen))) and len(seen) >= 2  # 0, 1, 2, ...: one per train step
        port = free_port()
        restarted = command(*learner_args, "--metrics-port", str(port))
        processes.append(restarted)
        assert "resumed at step" in first_line(restarted, re.escape("learner learner: run")).string
        deadline = time.monotonic() + 30
        while not [a for a in announced if a.learner_run_id != first_run]:
            assert time.monotonic() < deadline and restarted.poll() is None
            time.sleep(0.05)
        second_run = next(a.learner_run_id for a in announced if a.learner_run_id != first_run)
        assert versions(second_run)[0] == max(versions(first_run)) + 1  # never a version twice
        replies: list[bytes] = []
        deadline = time.monotonic() + 30  # a restarted learner on a loaded machine may answer late
        while not replies and time.monotonic() < deadline:
            replies = feeder.query(topics.weights_latest(RUN), b"", timeout=10)
        (reply,) = replies
        latest = decode(reply, Weights, max_bytes=WEIGHTS_MAX_BYTES)
        assert latest.learner_run_id == second_run and latest.policy_version > max(seen)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as response:
            exposition = response.read()
        if shutil.which("promtool"):  # Debian's prometheus package
            checked = subprocess.run(["promtool", "check", "metrics"], input=exposition, capture_output=True)
            assert checked.returncode == 0, checked.stdout + checked.stderr
        families = {f.name: f for f in text_string_to_metric_families(exposition.decode())}
        assert families["inet_learner_policy_version"].samples[0].value >= max(seen)
        sent = families["inet_bus_sent_messages"].samples
        assert any(s.name.endswith("_total") and s.labels["topic"] == "weights" and s.value for s in sent)
        out = stop(restarted)
        assert "stopped at step" in out and "Traceback" not in out
        feeder.close()
        stop(replay)
        stop(router)
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["learner", "--dir", "d"], "give the router with --connect"),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--preset", "nope"],
            "unknown training preset",
        ),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--publish-every", "0"],
            "must be an integer >= 1",
        ),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--device", "tpu"],
            "invalid choice: 'tpu'",
        ),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--replay-shards", "0"],
            "--replay-shards: must be an integer in 1..64, got 0",
        ),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--status-every", "0"],
            "--status-every must be > 0",
        ),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--name", "a/b"],
            "--name: instance name 'a/b'",
        ),
        (
            ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--threads", "0"],
            "must be an integer >= 1",
        ),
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
    fails(args, capsys, expected)


def test_a_folder_of_another_preset_is_a_clear_error(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    counters = {"train_steps": 0, "samples": 0, "policy_version": 0}
    body = checkpoint.Body(
        kind="learner",
        preset="rc4-cpu",
        train_config=train_preset("rc4-cpu").as_dict(),
        policy_config={},
        model={},
        optimizer={},
        counters=counters,
        rng=torch.get_rng_state(),
    )
    checkpoint.save(tmp_path, body, {})
    args = ["learner", "--connect", "tcp/127.0.0.1:1", "--dir", str(tmp_path), "--metrics-port", "0"]
    fails([*args, "--preset", "rc2-cpu"], capsys, "preset 'rc4-cpu', not 'rc2-cpu'")
