"""Bus throughput: transitions/s and MB/s from actors to the replay, over Zenoh vs the in-process bus.

The real parts on both buses: each actor is an Outbox (numbering, resend) on its own bus session,
publishing its batches and waiting for every Ack; the replay is a ReplayService over a ReplayCore
whose journal fsyncs every batch in a temporary folder; every session is wrapped in a MeteredBus as
in the services. The batches (64 rendered RC-8 expert steps each) are numbered by the Outbox before
the clock starts, so the figures time encode, bus, decode, journal and ack, not the env or the
actor's image compression. Actors are threads of this process, each with its own session (the
in-process bus has no other kind). Over Zenoh every session is a client of an `instructionet router`
subprocess on 127.0.0.1, so each batch and each ack crosses loopback TCP twice. Both buses run with a
0.5 ms GIL switch interval (SWITCH_INTERVAL). Wall-clock rates on a shared machine swing with its load,
so each bus is run in back-to-back pairs and the CPU time per batch (this process and the router) is
reported beside them.
"""

from __future__ import annotations

import argparse
import copy
import functools
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import NamedTuple

from prometheus_client import CollectorRegistry

from bench.common import parse_args, pin_cores, report
from bench.scenes import rendered_steps
from common.rollout.episode import Step
from common.wire import topics
from common.wire.bus import Bus
from common.wire.codec import decode, encode
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.messages import Ack
from common.wire.metered import MeteredBus
from common.wire.zenoh_bus import ZenohBus
from services.actor.outbox import Outbox
from services.replay.core import ReplayCore
from services.replay.service import ReplayService

BATCH = 64
RUN = "bench"
CAPACITY = 32768
"""The paper's replay size; a full 2-actor run (38,400 transitions) overflows it, so FIFO eviction happens."""
WINDOW = 64
"""Unacknowledged batches an actor keeps in flight (the Outbox's max_pending default)."""
RESEND_AFTER = 60.0
"""Every batch is numbered at time 0 of its run's clock, so its resend timer runs from the start: longer
than a whole run even on a loaded machine, so that on a healthy bus nothing is resent (`resends`)."""
DEADLINE = 120.0
SWITCH_INTERVAL = 0.0005
"""Seconds a thread holds the GIL while another waits (Python's default is 5 ms). The in-process bus hands
every message and every ack to a Python thread, which waits up to the interval for the GIL while the
replay decodes; at 5 ms that stall made the in-process baseline slower than Zenoh, whose network threads
need no GIL. A short interval makes the baseline closer to a bus that costs nothing, the stricter test."""
MB = 1e6


class Numbered:
    """An actor's batches, numbered once by its Outbox on a clock that starts with each run (now = 0)."""

    def __init__(self, name: str, chunks: Sequence[Sequence[Step]], count: int) -> None:
        self.outbox = Outbox(name, resend_after=RESEND_AFTER, max_backoff=RESEND_AFTER, max_pending=WINDOW)
        self.batches = [self.outbox.add(chunks[i % len(chunks)], 0.0) for i in range(count)]

    def fresh(self) -> Outbox:
        """A copy of the outbox with every batch pending again (the immutable batches are shared)."""
        return copy.deepcopy(self.outbox, {id(batch): batch for batch in self.batches})


class _Actor:
    """One actor: an Outbox on its own session, publishing its batches and waiting for every Ack."""

    def __init__(self, bus: Bus, numbered: Numbered) -> None:
        self.bus = bus
        self.outbox = numbered.fresh()
        self.name = self.outbox.actor_run_id
        self.batches = numbered.batches
        self.sent_bytes = 0
        self.sent_messages = 0
        self.error: BaseException | None = None
        self._key = topics.transitions(RUN)
        self._cond = threading.Condition()
        self._start = 0.0
        self._handle = bus.subscribe(topics.acks(RUN, self.name), self._on_ack)

    def _on_ack(self, key: str, payload: bytes) -> None:
        ack = decode(payload, Ack)
        with self._cond:
            self.outbox.ack(ack)
            self._cond.notify_all()

    def _send(self, payload: bytes) -> None:
        self.bus.publish(self._key, payload)
        self.sent_bytes += len(payload)
        self.sent_messages += 1

    def _wait(self, acked: int, deadline: float) -> None:
        """Until `acked` batches are acknowledged, resending what the Outbox says is due meanwhile."""
        while True:
            with self._cond:
                if self.outbox.acked >= acked:
                    return
                self._cond.wait(0.05)
                due = self.outbox.due(time.monotonic() - self._start)
            for batch in due:  # outside the lock: a blocking publish must not hold up the acks
                self._send(encode(batch))
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.name}: {self.outbox.acked} of {len(self.batches)} batches acked")

    def run(self, deadline: float) -> None:
        """Publish every batch with at most WINDOW unacknowledged, then wait for the last Ack."""
        self._start = time.monotonic()
        try:
            for sent, batch in enumerate(self.batches):
                self._wait(sent - WINDOW + 1, deadline)
                self._send(encode(batch))
            self._wait(len(self.batches), deadline)
        except BaseException as exc:  # reported by the caller, on the main thread
            self.error = exc

    def close(self) -> None:
        self._handle.close()
        self.bus.close()


def _wait_for(what: str, check: Callable[[], bool], timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise TimeoutError(f"no {what} within {timeout:.0f} s")
        time.sleep(0.01)


class Result(NamedTuple):
    """One run's figures."""

    transitions_per_s: float
    mb_per_s: float
    cpu_ms_per_batch: float
    """CPU time of this process (every thread, zenoh's included) and of the router, per batch."""
    router_cpu_ms_per_mb: float
    """CPU time of the router alone per MB of batches sent (0 on the in-process bus, which has none)."""
    resends: int


def cpu_seconds(pid: int) -> float:
    """CPU seconds that every thread of process `pid` has run (Linux schedstat, nanoseconds)."""
    total = 0
    for stat in Path(f"/proc/{pid}/task").glob("*/schedstat"):
        try:
            total += int(stat.read_text().split()[0])
        except (OSError, IndexError, ValueError):  # a thread that ended while we looked
            continue
    return total / 1e9


def run_once(make_bus: Callable[[], Bus], numbered: Sequence[Numbered], router_pid: int) -> Result:
    """An actor per `numbered` sends all its batches to a fresh replay; the run's figures."""
    with tempfile.TemporaryDirectory() as folder:
        replay_bus = make_bus()
        # The insert queue holds every actor's whole window: a full queue drops a batch for its actor
        # to resend RESEND_AFTER later, which would time the overload policy (tested in
        # tests/services/replay), not the bus.
        service = ReplayService(
            replay_bus, RUN, ReplayCore(folder, CAPACITY), queue_size=WINDOW * len(numbered)
        )
        senders = [_Actor(make_bus(), item) for item in numbered]
        total = sum(len(item.batches) for item in numbered)
        try:
            for sender in senders:  # a message published before the match would be lost
                _wait_for("replay subscriber", functools.partial(sender.bus.matched, topics.transitions(RUN)))
                _wait_for(
                    "ack subscriber", functools.partial(replay_bus.matched, topics.acks(RUN, sender.name))
                )
            threads = [threading.Thread(target=s.run, args=(time.monotonic() + DEADLINE,)) for s in senders]
            router_before = cpu_seconds(router_pid)
            cpu = time.process_time() + router_before
            start = time.perf_counter()
            for thread in threads:
                thread.start()
            for thread in threads:
                thread.join()
            seconds = time.perf_counter() - start
            router_cpu = cpu_seconds(router_pid) - router_before
            cpu = time.process_time() + router_before + router_cpu - cpu
            for sender in senders:
                if sender.error is not None:
                    raise RuntimeError(f"{sender.name} failed") from sender.error
            # An actor may hold its last Ack before the replay's publish call has returned, and a resent
            # batch may still be on its way: closing the session under a callback fails in the zenoh
            # binding ("Already borrowed"), so wait until the replay has answered or refused every message.
            messages = sum(s.sent_messages for s in senders)
            _wait_for(
                "the replay's last answer",
                lambda: service.acked + sum(service.rejected.values()) >= messages,
            )
            if service.core.store.inserted != total * BATCH:
                raise RuntimeError(f"the replay stored {service.core.store.inserted} transitions")
        finally:
            for sender in senders:
                sender.close()
            service.close()
            replay_bus.close()
    sent = sum(s.sent_bytes for s in senders)
    resends = sum(s.outbox.resends for s in senders)
    return Result(
        total * BATCH / seconds,
        sent / MB / seconds,
        1000 * cpu / total,
        1000 * router_cpu / (sent / MB),
        resends,
    )


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextmanager
def router(log: Path, config_file: Path | None = None) -> Iterator[tuple[str, int]]:
    """`instructionet router` (services.router.main) as a subprocess on a free loopback port.

    Yields its endpoint and process id.
    """
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    with open(log, "w") as out:
        process = subprocess.Popen(
            # The router command's own function, without the CLI that imports every other command.
            [
                sys.executable,
                "-c",
                "from pathlib import Path; from services.router.config import RouterConfig; "
                "from services.router.main import run; "
                f"run(RouterConfig(listen=({endpoint!r},), config_file={_path(config_file)}))",
            ],
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )
    try:
        _wait_for("router", lambda: "listening" in log.read_text() or process.poll() is not None, 30.0)
        if process.poll() is not None:
            raise RuntimeError(f"the router exited: {log.read_text()}")
        yield endpoint, process.pid
    finally:
        process.terminate()
        process.wait(timeout=30)


def _path(path: Path | None) -> str:
    """`path` as Python source for the router's command line."""
    return "None" if path is None else f"Path({str(path)!r})"


@contextmanager
def switch_interval(seconds: float) -> Iterator[None]:
    """Python's GIL switch interval set to `seconds` inside the block, and restored after."""
    previous = sys.getswitchinterval()
    sys.setswitchinterval(seconds)
    try:
        yield
    finally:
        sys.setswitchinterval(previous)


def inprocess_sessions() -> Callable[[], Bus]:
    """Sessions on one fresh in-process network (one per run, as one router per run would be)."""
    network = InProcessNetwork()
    return lambda: MeteredBus(InProcessBus(network), CollectorRegistry())


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--zenoh-config",
        type=Path,
        default=None,
        help="a zenoh config file (json5) for the router and every session, e.g. to turn shared memory off",
    )


def main(argv: Sequence[str] | None = None) -> None:
    """Measure and print the figures, then the JSON line."""
    args = parse_args(__doc__ or "", argv, _arguments)
    config_file = args.zenoh_config
    repeats, count = (3, 40) if args.quick else (9, 300)
    steps = rendered_steps(4 * BATCH, "rc-8")
    chunks = [steps[i : i + BATCH] for i in range(0, len(steps), BATCH)]
    actors = [Numbered(f"actor-{i}", chunks, count) for i in range(2)]
    runs: dict[str, list[Result]] = {}
    overheads: dict[int, list[float]] = {1: [], 2: []}
    cpu_overheads: dict[int, list[float]] = {1: [], 2: []}
    with (
        tempfile.TemporaryDirectory() as folder,
        router(Path(folder) / "router.log", config_file) as (endpoint, pid),
        switch_interval(SWITCH_INTERVAL),
    ):
        # Pinned after the router started: it is a process of its own, as in `instructionet up`.
        print(
            f"bus: {pin_cores(args.cores)}; router on {endpoint} (its own process, unpinned); "
            f"GIL switch interval {SWITCH_INTERVAL * 1000:g} ms"
        )
        buses: dict[str, Callable[[], Callable[[], Bus]]] = {
            "inprocess": inprocess_sessions,
            "zenoh": lambda: (
                lambda: MeteredBus(ZenohBus(connect=[endpoint], config_file=config_file), CollectorRegistry())
            ),
        }
        for repeat in range(repeats):
            for n in (1, 2):
                # A pair of runs back to back, in alternating order: the machine's noise falls on both.
                pair = {
                    kind: run_once(buses[kind](), actors[:n], pid)
                    for kind in sorted(buses, reverse=bool(repeat % 2))
                }
                for kind, result in pair.items():
                    runs.setdefault(f"{kind}_{n}", []).append(result)
                overheads[n].append(1 - pair["zenoh"].transitions_per_s / pair["inprocess"].transitions_per_s)
                cpu_overheads[n].append(
                    pair["zenoh"].cpu_ms_per_batch / pair["inprocess"].cpu_ms_per_batch - 1
                )
    figures: dict[str, float] = {}
    units: dict[str, str] = {}
    for name, results in sorted(runs.items()):
        figures[f"transitions_per_s_{name}"] = round(
            statistics.median(r.transitions_per_s for r in results), 1
        )
        figures[f"mb_per_s_{name}"] = round(statistics.median(r.mb_per_s for r in results), 2)
        figures[f"cpu_ms_per_batch_{name}"] = round(statistics.median(r.cpu_ms_per_batch for r in results), 3)
        units |= {f"transitions_per_s_{name}": "transitions/s", f"mb_per_s_{name}": "MB/s"}
        units[f"cpu_ms_per_batch_{name}"] = "ms of CPU (this process and the router) per batch of 64"
    # The capacity model's router cost (docs/services.md): its CPU per MB forwarded, both actor counts.
    figures["router_cpu_ms_per_mb"] = round(
        statistics.median(r.router_cpu_ms_per_mb for n in (1, 2) for r in runs[f"zenoh_{n}"]), 3
    )
    units["router_cpu_ms_per_mb"] = "ms of router CPU per MB of transition batches (each crosses it once)"
    for n in (1, 2):
        figures[f"bus_overhead_fraction_{n}"] = round(statistics.median(overheads[n]), 4)
        units[f"bus_overhead_fraction_{n}"] = "median over back-to-back pairs of 1 - zenoh/in-process rate"
        # Less sensitive than wall time to the other processes on the machine: what zenoh costs in CPU.
        figures[f"bus_cpu_overhead_fraction_{n}"] = round(statistics.median(cpu_overheads[n]), 4)
        units[f"bus_cpu_overhead_fraction_{n}"] = "median over pairs of zenoh/in-process CPU a batch - 1"
        said = {
            kind: f"{figures[f'transitions_per_s_{kind}_{n}']:,.0f} transitions/s "
            f"({figures[f'mb_per_s_{kind}_{n}']:.1f} MB/s, "
            f"{figures[f'cpu_ms_per_batch_{kind}_{n}']:.2f} ms CPU a batch)"
            for kind in ("zenoh", "inprocess")
        }
        pairs = ", ".join(f"{v:.0%}" for v in overheads[n])
        print(
            f"  {n} actor(s) x {count} batches of {BATCH}: zenoh {said['zenoh']}, in process "
            f"{said['inprocess']}; overhead {figures[f'bus_overhead_fraction_{n}']:.1%} (pairs: {pairs}), "
            f"CPU {figures[f'bus_cpu_overhead_fraction_{n}']:+.1%}"
        )
    figures["bus_overhead_fraction"] = max(
        figures["bus_overhead_fraction_1"], figures["bus_overhead_fraction_2"]
    )
    units["bus_overhead_fraction"] = (
        "the worse of bus_overhead_fraction_1 and _2 (issue 17's target <= 0.05; issue 9's was 0.10)"
    )
    resends = sum(r.resends for results in runs.values() for r in results)
    figures["resends"] = float(resends)
    units["resends"] = "batches"
    print(f"  medians of {repeats}; batches resent: {resends} (0 on a healthy bus)")
    report("bus", figures, units)


if __name__ == "__main__":
    main()
