"""The services under attack: real `python -m cli` processes behind a real router on 127.0.0.1.

Each service's stdout and stderr go to its own log file (the attacks measure how much it grows), its
memory is read from /proc/PID/status, and what it refused from its /metrics. Nothing here attacks:
that is `attacker.py`, which knows nothing of the project.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from prometheus_client.parser import text_string_to_metric_families

from tests.helpers import free_port

ROOT = Path(__file__).resolve().parents[2]
START_TIMEOUT = 120.0
"""Seconds for every service to answer /metrics and the pipeline to flow (a loaded 2-core box)."""

ACTOR_NICENESS = 5
"""The actor steps as fast as it can: below the others, it takes only the CPU they leave it (2 cores)."""

RSS_GROWTH = 200 * 2**20
"""The most a service's resident memory may grow during one attack."""
LOG_GROWTH = 100 * 2**10
"""The most a service's log may grow during one attack."""


class Service:
    """One `python -m cli ...` process, its log file and its /metrics."""

    def __init__(
        self, name: str, args: list[str], folder: Path, metrics_port: int | None, niceness: int = 0
    ) -> None:
        self.name = name
        self.args = args
        self.niceness = niceness
        self.log = folder / f"{name}.log"
        self.metrics_port = metrics_port
        self.process = self._start()

    def _start(self) -> subprocess.Popen[bytes]:
        with open(self.log, "ab") as handle:  # the child keeps its own descriptor
            nice = ["nice", "-n", str(self.niceness)] if self.niceness else []  # nice execs: the same pid
            return subprocess.Popen(
                [*nice, sys.executable, "-m", "cli", *self.args],
                stdout=handle,
                stderr=subprocess.STDOUT,
                cwd=ROOT,
                env={**os.environ, "PYTHONUNBUFFERED": "1"},
            )

    def restart(self) -> None:
        """Start the same command again (after `stop`), appending to the same log."""
        assert self.process.poll() is not None, f"{self.name} is still running"
        self.process = self._start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.metrics_port}/metrics"

    def running(self) -> bool:
        return self.process.poll() is None

    def answers(self) -> bool:
        """Whether its /metrics answers (always true for the router, which has none)."""
        if self.metrics_port is None:
            return True
        try:
            with urllib.request.urlopen(self.url, timeout=5) as response:
                return response.status == 200
        except (OSError, urllib.error.URLError):
            return False

    def rss(self) -> int:
        """Resident memory in bytes (VmRSS)."""
        text = Path(f"/proc/{self.process.pid}/status").read_text()
        found = re.search(r"^VmRSS:\s+(\d+) kB", text, re.MULTILINE)
        assert found, f"no VmRSS for {self.name}"
        return int(found.group(1)) * 1024

    def log_size(self) -> int:
        return self.log.stat().st_size

    def tail(self, lines: int = 40) -> str:
        return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])

    def metrics(self) -> dict[tuple[str, frozenset[tuple[str, str]]], float]:
        """Every sample of its /metrics: (sample name, labels) -> value."""
        assert self.metrics_port is not None, f"{self.name} has no /metrics"
        with urllib.request.urlopen(self.url, timeout=10) as response:
            text = response.read().decode()
        return {
            (s.name, frozenset(s.labels.items())): s.value
            for family in text_string_to_metric_families(text)
            for s in family.samples
        }

    def value(self, name: str, **labels: str) -> float:
        """One sample of its /metrics (`name` as exported, e.g. "inet_replay_rejected_total"); 0 if absent."""
        return self.metrics().get((name, frozenset(labels.items())), 0.0)

    def rejected(self, reason: str) -> float:
        service = "actor" if self.name.startswith("actor") else self.name
        return self.value(f"inet_{service}_rejected_total", reason=reason)

    def rejected_total(self) -> float:
        """Every refusal it counted, whatever the reason."""
        service = "actor" if self.name.startswith("actor") else self.name
        return sum(v for (name, _), v in self.metrics().items() if name == f"inet_{service}_rejected_total")

    def restored(self, timeout: float) -> int:
        """A (re)started replay's "N transitions restored", from its last start line."""

        def found() -> re.Match[str] | None:
            text = self.log.read_text(errors="replace").split(": stopped with ")[-1]
            return re.search(r"(\d+) transitions restored", text)

        wait_for(lambda: found() is not None or not self.running(), timeout, f"{self.name} to start")
        match = found()
        assert match is not None, self.tail()
        return int(match.group(1))

    def stop(self, timeout: float = 60.0) -> int:
        """SIGTERM, wait, and the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def kill(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait()


def wait_for(condition: Callable[[], bool], timeout: float, what: str, run: Run | None = None) -> None:
    """Poll `condition` until true; fail naming `what` (and the services' logs, and who died)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if run is not None:
            run.assert_running()
        if time.monotonic() > deadline:
            raise AssertionError(
                f"timed out after {timeout:g} s waiting for {what}" + (run.tails() if run else "")
            )
        time.sleep(0.25)


@dataclass
class Run:
    """Router, replay, learner, evaluator and one actor of one run, with or without signatures."""

    folder: Path
    run: str
    signed: bool
    services: dict[str, Service] = field(default_factory=dict)
    endpoint: str = ""
    keys: Path | None = None

    @property
    def router(self) -> Service:
        return self.services["router"]

    @property
    def replay(self) -> Service:
        return self.services["replay"]

    @property
    def learner(self) -> Service:
        return self.services["learner"]

    @property
    def evaluator(self) -> Service:
        return self.services["evaluator"]

    @property
    def actor(self) -> Service:
        return self.services["actor"]

    def _credentials(self, name: str) -> list[str]:
        return credentials(self.keys, name)

    def start(self) -> None:
        if self.signed:
            self.keys = make_keys(self.folder / "keys")
        router, self.endpoint = start_router(self.folder)
        self.services["router"] = router
        bus = ["--connect", self.endpoint, "--run", self.run, "--status-every", "5"]
        ports = {name: free_port() for name in ("learner", "evaluator", "actor")}
        self.services["replay"] = start_replay(
            self.folder, self.endpoint, self.run, self._credentials("replay")
        )
        self.services["learner"] = Service(
            "learner",
            ["learner", *bus, *self._credentials("learner"), "--dir", str(self.folder / "learner")]
            + ["--device", "cpu", "--threads", "1", "--batch-size", "4", "--publish-every", "2"]
            + ["--checkpoint-every", "100000", "--metrics-port", str(ports["learner"])],
            self.folder,
            ports["learner"],
        )
        self.services["evaluator"] = Service(
            "evaluator",
            ["evaluator", *bus, *self._credentials("evaluator"), "--dir", str(self.folder / "eval")]
            + ["--episodes", "1", "--every", "1000000", "--no-labels", "--device", "cpu"]
            + ["--metrics-port", str(ports["evaluator"])],
            self.folder,
            ports["evaluator"],
        )
        self.services["actor"] = Service(
            "actor",
            ["actor", *bus, *self._credentials("actor0"), "--name", "actor0", "--envs", "2"]
            + ["--batch-size", "8", "--seed", "0", "--device", "cpu"]
            + ["--metrics-port", str(ports["actor"])],
            self.folder,
            ports["actor"],
            niceness=ACTOR_NICENESS,
        )
        wait_for(lambda: all(s.answers() for s in self.services.values()), START_TIMEOUT, "/metrics", self)
        # Two publications before any attack: the learner has built its held-out probe, run it and
        # taken its first steps, so what it allocates for them is not counted as an attack's growth.
        wait_for(
            lambda: (
                self.actor.value("inet_actor_batches_total", result="acked") >= 1
                and self.learner.value("inet_learner_policy_version") >= 2
                and self.actor.value("inet_actor_policy_version") >= 1
            ),
            START_TIMEOUT,
            "acked batches, two publications and weights at the actor",
            self,
        )

    @property
    def actor_run_id(self) -> str:
        found = re.search(r"^actor (\S+): run ", self.actor.log.read_text(), re.MULTILINE)
        assert found, self.actor.tail()
        return found.group(1)

    def assert_running(self) -> None:
        dead = [name for name, s in self.services.items() if not s.running()]
        assert not dead, f"died: {dead}" + self.tails(dead)

    def assert_alive(self) -> None:
        """Every service still running and its /metrics answering."""
        self.assert_running()
        silent = [name for name, s in self.services.items() if not s.answers()]
        assert not silent, f"/metrics does not answer: {silent}" + self.tails(silent)

    def tails(self, names: list[str] | None = None) -> str:
        return "".join(
            f"\n--- {name}.log ---\n{service.tail()}"
            for name, service in self.services.items()
            if names is None or name in names
        )

    @contextlib.contextmanager
    def bounded(self, rss: int = RSS_GROWTH, log: int = LOG_GROWTH) -> Iterator[None]:
        """Around one attack: every service survives it, its memory and its log grow less than the bounds."""
        self.assert_alive()
        before = {name: (s.rss(), s.log_size()) for name, s in self.services.items()}
        yield
        self.assert_alive()
        for name, service in self.services.items():
            grown_rss = service.rss() - before[name][0]
            grown_log = service.log_size() - before[name][1]
            assert grown_rss < rss, f"{name} grew {grown_rss / 2**20:.0f} MB of RSS" + self.tails([name])
            assert grown_log < log, f"{name}'s log grew {grown_log} bytes" + self.tails([name])

    def stop(self) -> None:
        order = ["actor", "evaluator", "learner", "replay", "router"]
        for name in order:
            if name in self.services:
                self.services[name].stop()

    def kill(self) -> None:
        for service in self.services.values():
            service.kill()


KEYS = ("learner", "replay", "evaluator", "actor0", "actor1")


def make_keys(folder: Path) -> Path:
    """`instructionet keys FOLDER learner replay evaluator actor0 actor1`: the run's keys and trusted.json."""
    subprocess.run(
        [sys.executable, "-m", "cli", "keys", str(folder), *KEYS], check=True, capture_output=True, cwd=ROOT
    )
    return folder


def credentials(keys: Path | None, name: str) -> list[str]:
    """The options that give service `name` its key and the run's trusted keys (none: unsigned)."""
    if keys is None:
        return []
    return ["--signing-key", str(keys / f"{name}.key"), "--trusted-keys", str(keys / "trusted.json")]


def start_router(folder: Path) -> tuple[Service, str]:
    """`instructionet router` on a free loopback port, once it listens; and its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = Service("router", ["router", "--listen", endpoint], folder, None)
    deadline = time.monotonic() + 30
    while "listening on" not in router.log.read_text():
        assert router.running() and time.monotonic() < deadline, router.tail()
        time.sleep(0.1)
    return router, endpoint


def start_replay(folder: Path, endpoint: str, run: str, options: list[str]) -> Service:
    """`instructionet replay` of `run` in folder/replay (a small --min-size, no rate limiter)."""
    port = free_port()
    return Service(
        "replay",
        ["replay", "--connect", endpoint, "--run", run, "--status-every", "5", *options]
        + ["--dir", str(folder / "replay"), "--min-size", "16", "--metrics-port", str(port)],
        folder,
        port,
    )


@contextlib.contextmanager
def started(folder: Path, run: str, signed: bool) -> Iterator[Run]:
    """A started Run; every process is stopped (killed if need be) at the end."""
    found = Run(folder, run, signed)
    try:
        found.start()
        yield found
    finally:
        try:
            found.stop()
        finally:
            found.kill()


@contextlib.contextmanager
def replay_alone(folder: Path, run: str, signed: bool) -> Iterator[Run]:
    """A Run of only the router and the replay (they start in seconds: no torch), stopped at the end."""
    found = Run(folder, run, signed)
    try:
        if signed:
            found.keys = make_keys(folder / "keys")
        found.services["router"], found.endpoint = start_router(folder)
        found.services["replay"] = start_replay(
            folder, found.endpoint, run, credentials(found.keys, "replay")
        )
        wait_for(found.replay.answers, START_TIMEOUT, "the replay's /metrics", found)
        yield found
    finally:
        try:
            found.stop()
        finally:
            found.kill()
