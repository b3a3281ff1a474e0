"""Faults on loopback: an actor killed and replaced, the replay killed and restarted, the router bounced."""

from __future__ import annotations

import re
import signal
import subprocess
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from services.launcher.progress import scrape, total
from tests.helpers import Followed, command, first_line, follow, free_port

pytestmark = [pytest.mark.slow, pytest.mark.egl]
RUN = "faults"


def _metric(port: int, name: str, **labels: str) -> float:
    return total(scrape(f"http://127.0.0.1:{port}/metrics"), name, **labels) or 0.0


class _Services:
    """The processes of the test by name, each one's output followed so that no pipe fills up."""

    def __init__(self) -> None:
        self.running: dict[str, subprocess.Popen[str]] = {}
        self.output: dict[str, Followed] = {}

    def start(self, name: str, *args: str, first: str | None = None) -> re.Match[str] | None:
        """Start `instructionet ARGS`; with `first`, wait for the line it matches, read before following."""
        process = command(*args)
        self.running[name] = process
        found = None if first is None else first_line(process, first)
        self.output[name] = follow(process)
        return found

    def kill(self, name: str) -> None:
        """SIGKILL: no cleanup at all."""
        process = self.running.pop(name)
        process.kill()
        process.wait()

    def stop(self, name: str) -> int:
        """SIGTERM, then wait; the exit status."""
        process = self.running.pop(name)
        process.send_signal(signal.SIGTERM)
        return process.wait(timeout=90)

    def tails(self) -> str:
        return "\n".join(f"--- {n}\n" + "".join(list(f.lines)[-8:]) for n, f in self.output.items())

    def until(self, condition: Callable[[], bool], what: str, seconds: float = 240.0) -> None:
        deadline = time.monotonic() + seconds
        while not condition():
            assert time.monotonic() < deadline, f"timed out waiting for {what}\n{self.tails()}"
            time.sleep(0.5)


def test_services_survive_killed_actors_a_killed_replay_and_a_bounced_router(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = ["--connect", endpoint, "--run", RUN]
    ports = {name: free_port() for name in ("replay", "learner", "actor_a", "actor_b")}
    replay_args = [
        "replay", *bus, "--dir", str(tmp_path / "replay"), "--min-size", "64", "--status-every", "5",
        "--metrics-port", str(ports["replay"]),
    ]  # fmt: skip
    actor_args = ["actor", *bus, "--envs", "2", "--status-every", "5"]
    services = _Services()
    version = lambda: _metric(ports["learner"], "inet_learner_policy_version")  # noqa: E731
    inserted = lambda: _metric(ports["replay"], "inet_replay_inserts_total")  # noqa: E731
    try:
        services.start("router", "router", "--listen", endpoint, first="listening")
        services.start("replay", *replay_args)
        services.start(
            "learner", "learner", *bus, "--dir", str(tmp_path / "learner"), "--publish-every", "1",
            "--device", "cpu", "--status-every", "5", "--metrics-port", str(ports["learner"]),
        )  # fmt: skip
        services.start("actor_a", *actor_args, "--name", "a", "--metrics-port", str(ports["actor_a"]))
        services.until(lambda: version() >= 2, "two weight versions")

        # kill -9 an actor: the replay and the learner go on; a new actor joins with current weights.
        services.kill("actor_a")
        now_version, now_inserted = version(), inserted()
        joined = services.start(
            "actor_b", *actor_args, "--name", "b", "--metrics-port", str(ports["actor_b"]),
            first=r"policy version (\d+), connected",
        )  # fmt: skip
        assert joined is not None and int(joined.group(1)) >= now_version - 1 >= 1, joined
        services.until(
            lambda: inserted() > now_inserted and version() > now_version, "replay and learner going on"
        )

        # kill -9 the replay: every transition it acknowledged is back after the restart.
        acked = 64 * _metric(ports["actor_b"], "inet_actor_batches_total", result="acked")
        held = inserted()
        services.kill("replay")
        line = services.start("replay", *replay_args, first=r"(\d+) transitions restored")
        assert line is not None
        restored = int(line.group(1))
        assert restored >= max(acked, 1) and restored >= held, (line.string, acked, held)
        services.until(lambda: inserted() > restored, "inserts after the replay's restart")

        # Stop the router for a few seconds: every service reconnects by itself.
        assert services.stop("router") == 0
        time.sleep(3)
        services.start("router", "router", "--listen", endpoint, first="listening")
        after_inserted, after_version = inserted(), version()
        services.until(
            lambda: inserted() > after_inserted and version() > after_version,
            "work after the router's return",
        )
        statuses = {name: services.stop(name) for name in ("actor_b", "learner", "replay", "router")}
        assert set(statuses.values()) == {0}, (statuses, services.tails())
    finally:
        for process in services.running.values():
            process.kill()
            process.wait()
