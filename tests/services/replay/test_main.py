"""`instructionet replay` as a process behind a router: acks over Zenoh, and a restart keeps what it acked."""

from __future__ import annotations

import re
import threading
import time
import urllib.request
from pathlib import Path

import pytest
from prometheus_client.parser import text_string_to_metric_families

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy
from common.train.transitions import batch_from_steps
from common.wire import topics
from common.wire.codec import decode, encode
from common.wire.messages import Ack, Heartbeat, SampleBatch, SampleRequest
from common.wire.zenoh_bus import ZenohBus
from tests.fakes import FakeRenderer
from tests.helpers import command, fails, first_line, free_port, stop

pytestmark = pytest.mark.slow
RUN = "e2e"


def _sample(bus: ZenohBus, count: int) -> SampleBatch | None:
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        replies = bus.query(topics.sample(RUN), encode(SampleRequest("test", count)), timeout=2)
        if replies:
            return decode(replies[0], SampleBatch)
        time.sleep(0.1)
    return None


def test_acked_batches_survive_a_replay_restart(tmp_path: Path) -> None:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    steps = [s for i in range(2) for s in run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)]
    env.close()
    batches = [batch_from_steps("actor-e2e", seq, steps[i : i + 4]) for seq, i in enumerate(range(0, 16, 4))]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = command("router", "--listen", endpoint)
    processes = [router]
    try:
        assert router.stdout is not None and "listening" in router.stdout.readline()
        replay_args = ["replay", "--connect", endpoint, "--run", RUN, "--dir", str(tmp_path / "replay")]
        port = free_port()
        replay = command(
            *replay_args, "--status-every", "0.5", "--metrics-port", str(port), "--mode-weights", "insert=2"
        )
        processes.append(replay)
        first_line(replay, re.escape("sampling by mode weight (insert=2), 0 transitions restored"))
        actor = ZenohBus(connect=[endpoint])
        acks: list[Ack] = []
        got = threading.Event()

        def on_ack(key: str, payload: bytes) -> None:
            acks.append(decode(payload, Ack))
            if len(acks) == len(batches):
                got.set()

        actor.subscribe(topics.acks(RUN, "actor-e2e"), on_ack)
        beats: list[Heartbeat] = []
        actor.subscribe(topics.status_all(RUN), lambda key, payload: beats.append(decode(payload, Heartbeat)))
        deadline = time.monotonic() + 20
        while not actor.matched(topics.transitions(RUN)) and time.monotonic() < deadline:
            time.sleep(0.05)
        for batch in batches:
            actor.publish(topics.transitions(RUN), encode(batch))
        assert got.wait(20) and sorted(a.seq for a in acks) == [0, 1, 2, 3]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=10) as response:
            families = {f.name: f for f in text_string_to_metric_families(response.read().decode())}
        assert families["inet_replay_inserts"].samples[0].value == 16
        deadline = time.monotonic() + 10  # a Heartbeat every --status-every seconds, naming the replay
        while not any(b.figures.get("inserts_total") == 16 for b in beats) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert beats and beats[-1].role == "replay" and beats[-1].figures["inserts_total"] == 16
        assert {
            s.labels["result"]: s.value
            for s in families["inet_replay_batches"].samples
            if s.name.endswith("_total")
        } == {"stored": 4.0}
        assert "stopped with 16 inserted" in stop(replay)
        restarted = command(*replay_args, "--metrics-port", "0")
        processes.append(restarted)
        first_line(restarted, re.escape("16 transitions restored"))
        sample = _sample(actor, 8)
        assert sample is not None and len(sample.transitions) == 8 and sample.replay_size == 16
        actor.close()
        stop(restarted)
        stop(router)
    finally:
        for process in processes:
            if process.poll() is None:
                process.kill()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["replay", "--dir", "d"], "give the router with --connect"),
        (["replay", "--connect", "tcp/127.0.0.1:1", "--run", "a/b", "--dir", "d"], "--run: run name 'a/b'"),
        (
            ["replay", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--samples-per-insert", "0"],
            "must be > 0",
        ),
        (
            ["replay", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--capacity", "0"],
            "must be an integer >= 1",
        ),
        (
            ["replay", "--connect", "tcp/127.0.0.1:1", "--dir", "d", "--shard", "64"],
            "--shard: must be an integer in 0..63, got 64",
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
