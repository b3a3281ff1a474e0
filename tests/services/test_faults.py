"""Faults on loopback: an actor killed and replaced, the replay killed and restarted, the router bounced."""

from __future__ import annotations

import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from services.launcher.progress import scrape, total
from tests.helpers import command, first_line, free_port, stop

pytestmark = [pytest.mark.slow, pytest.mark.egl]
RUN = "faults"


def _metric(port: int, name: str, **labels: str) -> float:
    return total(scrape(f"http://127.0.0.1:{port}/metrics"), name, **labels) or 0.0


def _until(condition: Callable[[], bool], what: str, seconds: float = 240.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.5)


def test_services_survive_killed_actors_a_killed_replay_and_a_bounced_router(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = ["--connect", endpoint, "--run", RUN]
    ports = {name: free_port() for name in ("replay", "learner", "actor_a", "actor_b")}
    replay_args = [
        "replay", *bus, "--dir", str(tmp_path / "replay"), "--min-size", "64", "--status-every", "1",
        "--metrics-port", str(ports["replay"]),
    ]  # fmt: skip
    actor_args = [*bus, "--envs", "2", "--status-every", "1"]
    router = command("router", "--listen", endpoint)
    first_line(router, "listening")
    replay = command(*replay_args)
    learner = command(
        "learner", *bus, "--dir", str(tmp_path / "learner"), "--publish-every", "1", "--device", "cpu",
        "--metrics-port", str(ports["learner"]),
    )  # fmt: skip
    actor_a = command("actor", *actor_args, "--name", "a", "--metrics-port", str(ports["actor_a"]))
    running = [router, replay, learner, actor_a]
    try:
        version = lambda: _metric(ports["learner"], "inet_learner_policy_version")  # noqa: E731
        inserted = lambda: _metric(ports["replay"], "inet_replay_inserts_total")  # noqa: E731
        _until(lambda: version() >= 2, "two weight versions")

        # kill -9 an actor: the replay and the learner go on; a new actor joins with current weights.
        actor_a.kill()
        actor_a.wait()
        running.remove(actor_a)
        acked = 64 * _metric(ports["actor_a"], "inet_actor_batches_total", result="acked")  # gone: 0
        now_version, now_inserted = version(), inserted()
        actor_b = command("actor", *actor_args, "--name", "b", "--metrics-port", str(ports["actor_b"]))
        running.append(actor_b)
        joined = int(first_line(actor_b, r"policy version (\d+), connected").group(1))
        assert joined >= now_version - 1 >= 1  # acting with the learner's weights from its first step
        _until(lambda: inserted() > now_inserted and version() > now_version, "replay and learner going on")

        # kill -9 the replay: every transition it acknowledged is back after the restart.
        acked = 64 * _metric(ports["actor_b"], "inet_actor_batches_total", result="acked")
        held = inserted()
        replay.kill()
        replay.wait()
        running.remove(replay)
        replay = command(*replay_args)
        running.append(replay)
        restored = int(first_line(replay, r"(\d+) transitions restored").group(1))
        assert restored >= max(acked, 1) and restored >= held
        _until(lambda: inserted() > restored, "inserts after the replay's restart")

        # Stop the router for a few seconds: every service reconnects by itself.
        stop(router)
        running.remove(router)
        time.sleep(3)
        router = command("router", "--listen", endpoint)
        running.append(router)
        first_line(router, "listening")
        after_inserted, after_version = inserted(), version()
        _until(
            lambda: inserted() > after_inserted and version() > after_version,
            "work after the router's return",
        )
    finally:
        for process in reversed(running):
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
        for process in running:
            process.communicate(timeout=60)
    assert all(p.returncode == 0 for p in running), [p.returncode for p in running]
