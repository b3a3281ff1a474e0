"""`instructionet up` end to end, 2 replay shards, limiter on: weights advance, transitions once, evals."""

from __future__ import annotations

import csv
import json
import re
import signal
import subprocess
import time
import urllib.request
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from cli import main
from common.wire.codec import decode
from common.wire.messages import Transition
from common.wire.topics import shard_of
from services.launcher.progress import scrape, total
from services.replay.core import ReplayCore
from tests.helpers import command, follow, free_port

pytestmark = [pytest.mark.slow, pytest.mark.egl]


def _metric(url: str, name: str, **labels: str) -> float:
    return total(scrape(url), name, **labels) or 0.0


def test_up_trains_evaluates_and_stores_every_transition_exactly_once(tmp_path: Path) -> None:
    out, base = tmp_path / "run", free_port()
    up = command(
        "up", "--out", str(out), "--actors", "2", "--envs", "2", "--router-port", str(free_port()),
        "--metrics-base", str(base), "--min-size", "64", "--publish-every", "1",
        "--eval-every", "2", "--eval-episodes", "1", "--replay-shards", "2",
    )  # fmt: skip
    output = follow(up)
    try:
        learner = f"http://127.0.0.1:{base + 1}/metrics"
        actors = [f"http://127.0.0.1:{base + 3 + i}/metrics" for i in range(2)]
        deadline = time.monotonic() + 240
        while not (
            _metric(learner, "inet_learner_policy_version") >= 3
            and (out / "eval" / "results.csv").exists()
            and list((out / "eval" / "mcap").glob("*.mcap"))
        ):
            assert up.poll() is None, output.text()
            assert time.monotonic() < deadline, "no 3 weight versions and an evaluation in time"
            time.sleep(1)
        exports = {
            name: urllib.request.urlopen(f"http://127.0.0.1:{base + i}/metrics", timeout=5).read()
            for i, name in enumerate(["replay0", "learner", "evaluator", "actor0", "actor1", "replay1"])
        }
        alive = _metric(learner, "inet_actors_alive")
        acked = [_metric(url, "inet_actor_batches_total", result="acked") for url in actors]
    finally:
        up.send_signal(signal.SIGINT)  # what Ctrl-C does
        up.wait(timeout=120)
    printed = output.text(wait=10)
    assert up.returncode == 0, printed
    assert alive == 2 and all(a > 0 for a in acked)
    for name, text in exports.items():  # Prometheus' own linter on every service's real /metrics
        check = subprocess.run(["promtool", "check", "metrics"], input=text, capture_output=True)
        assert check.returncode == 0, (name, check.stdout, check.stderr)
        assert b"inet_bus_sent_bytes_total" in text and b"inet_bus_received_messages_total" in text, name
    assert "evaluations (" in printed and "MCAP:" in printed and str(out / "logs") in printed
    # The learning shown: the loss at the first and the last publication, and the run's curve.
    assert re.search(r"training loss: [0-9.]+ at step [0-9]+ \(v[0-9]+\).* -> [0-9.]+ at step", printed), (
        printed
    )
    assert (out / "curve.png").stat().st_size > 1000
    lines = [json.loads(line) for line in (out / "learner" / "log.jsonl").read_text().splitlines()]
    assert len(lines) >= 3 and "heldout/accuracy/mode" in lines[-1] and "loss/color" in lines[-1]
    ports = json.loads((out / "ports.json").read_text())
    assert set(ports["metrics"]) == {"replay0", "replay1", "learner", "evaluator", "actor0", "actor1"}

    # Every transition an actor sent is in its shard's replay once: per actor run, whole batches from
    # seq 0 with no gaps, no (episode, step) twice, and at least every batch the actor saw acknowledged.
    by_source: Counter[str] = Counter()
    steps = set()
    held = 0
    for shard in (0, 1):
        core = ReplayCore(out / "replay" / str(shard), capacity=1 << 20)
        rows = core.store.state()["transitions"]
        core.close()
        held += len(rows)
        for source, blob in rows:
            assert shard_of(source, 2) == shard  # an actor's batches all reach the shard it hashes to
            t = decode(blob, Transition)
            steps.add((source, t.episode_id, t.index))
            by_source[source] += 1
    assert len(steps) == held and len(by_source) == 2
    for count, acked_batches in zip(sorted(by_source.values()), sorted(acked), strict=True):
        assert count % 64 == 0 and count >= 64 * acked_batches

    with open(out / "eval" / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert rows and all(0 <= float(r["f1b"]) <= 1 for r in rows)
    mcap = sorted((out / "eval" / "mcap").glob("*.mcap"))[0]
    with open(mcap, "rb") as handle:
        summary = make_reader(handle).get_summary()
    assert summary is not None
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert {"/action", "/expert", "/step", "/scores"} <= set(schemas)
    assert schemas["/observation"] == schemas["/target"] == "foxglove.CompressedImage"
    assert main(["episode", "replay", str(mcap)]) == 0
