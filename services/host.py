"""What every service process shares: the host around it, and the count of the messages it refuses.

The host opens the bus, serves /metrics, turns SIGINT and SIGTERM into a stop event, prints the status
lines and closes everything in order.

A service's `run(config)` (services/<svc>/main.py) builds its core, then::

    with Host(config.bus, config.service, metrics.registry) as host:
        service = host.closing(ReplayService(host.bus, config.bus.run, core, metrics=metrics))
        print(f"replay ...: ..., {host.connected}", flush=True)
        host.report(lambda: "replay ...: status")  # until SIGINT or SIGTERM
    print("replay ...: stopped ...", flush=True)
"""

from __future__ import annotations

import logging
import math
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from types import TracebackType
from typing import TYPE_CHECKING, Protocol, TypeVar

from services.signals import close_within, stop_on_signals

if TYPE_CHECKING:
    import prometheus_client
    from prometheus_client import CollectorRegistry

    from common.errors import WireError
    from common.wire.messages import Heartbeat
    from common.wire.metered import MeteredBus
    from common.wire.signing import Credentials
    from services.config import BusConfig, ServiceConfig


LOG_EVERY = 10.0
"""Seconds between two log lines of one rejection reason: a flood is counted in full, logged sparsely."""


class Rejections(Mapping[str, int]):
    """Messages a service refused, by reason: counted, exported and logged, the log rate-limited.

    Counted here (its status line prints them), in its `inet_<service>_rejected_total{reason}`, and
    logged by the service's logger: at most one line per reason every `log_every` seconds, the next
    one saying how many went unlogged since, so a client sending garbage cannot fill the disk through
    the log. Reads as a Counter: a reason never seen counts 0, and `dict(rejections)` is what the
    status line shows.

    Args:
        metric: the service's rejected counter, labelled by reason.
        log: the service module's logger.
        log_every: seconds between two log lines of one reason.
        clock: the time source (tests pass a fake one).
    """

    def __init__(
        self,
        metric: prometheus_client.Counter,
        log: logging.Logger,
        log_every: float = LOG_EVERY,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._counts: Counter[str] = Counter()
        self._metric = metric
        self._log = log
        self._log_every = log_every
        self._clock = clock
        self._logged: dict[str, float] = {}
        self._unlogged: Counter[str] = Counter()
        self._lock = threading.Lock()  # bus threads record at once

    def record(
        self, reason: str, message: str | None = None, *args: object, level: int = logging.WARNING
    ) -> None:
        """Count one refusal for `reason`; log `message % args` at `level`, rate-limited (None: never).

        A reason logged less than `log_every` seconds ago is counted but not logged; its next line says
        how many went unlogged.
        """
        with self._lock:
            self._counts[reason] += 1
            self._metric.labels(reason).inc()
            if message is None:
                return
            now = self._clock()
            if now - self._logged.get(reason, -math.inf) < self._log_every:
                self._unlogged[reason] += 1
                return
            self._logged[reason], skipped = now, self._unlogged.pop(reason, 0)
        if skipped:
            message = f"{message} (and {skipped} more {reason} since the last line)"
        self._log.log(level, message, *args)

    def refuse(self, key: str, exc: WireError) -> None:
        """A message on `key` refused with `exc`: counted by its reason, logged as a warning."""
        self.record(exc.reason, "rejected a message on %s: %s", key, exc)

    def __getitem__(self, reason: str) -> int:
        return self._counts[reason]

    def __contains__(self, reason: object) -> bool:
        return reason in self._counts

    def __iter__(self) -> Iterator[str]:
        return iter(self._counts)

    def __len__(self) -> int:
        return len(self._counts)

    def __repr__(self) -> str:
        return f"Rejections({dict(self._counts)})"


def security_notes(bus: BusConfig, credentials: Credentials) -> list[str]:
    """What a service says at start about its bus's authentication (nothing when all is in place)."""
    from common.wire.signing import Signer

    notes = []
    if not credentials.authenticated:
        notes.append(
            "the bus is unauthenticated (no --trusted-keys): any client that reaches the router may "
            "publish weights and transitions (deploy/README.md, threat model)"
        )
    if credentials.signer is None and credentials.authenticated:
        notes.append("no --signing-key: what this service publishes goes unsigned")
    if bus.signing_key is not None and Signer.exposed(bus.signing_key):
        notes.append(f"the signing key {bus.signing_key} is readable by others: chmod 600 it")
    return notes


class _Closes(Protocol):
    def close(self) -> None: ...


_C = TypeVar("_C", bound=_Closes)


class Host:
    """The process around one service, as a context manager.

    On entry /metrics is served (unless its port is 0), the MeteredBus over a ZenohBus is open on the
    config's endpoints and client config file, and SIGINT and SIGTERM set `stop`. On exit `stop` is set,
    the threads it started are joined, the signal handlers are put back, what `closing` was given is
    closed (last first), then the bus. A thread's failure (`thread`) stops the host and waits in
    `failure` for the caller, who may first say it stopped.

    Args:
        bus: where the bus goes.
        service: status lines and /metrics.
        registry: the service's metrics (the bus's own go in it too).
    """

    def __init__(self, bus: BusConfig, service: ServiceConfig, registry: CollectorRegistry) -> None:
        from common.telemetry.metrics import serve
        from common.wire.metered import MeteredBus
        from common.wire.zenoh_bus import ZenohBus

        self.config = service
        self.endpoints = bus.connect
        self.run = bus.run
        serve(registry, service.metrics_port, service.metrics_addr)
        self.credentials = bus.credentials()
        """What the service signs with and whom it trusts (docs/wire.md, Signatures)."""
        for line in security_notes(bus, self.credentials):
            print(f"warning: {line}", file=sys.stderr, flush=True)
        self.bus: MeteredBus = MeteredBus(
            ZenohBus(connect=list(bus.connect), config_file=bus.config_file), registry
        )
        self.stop, self._restore_signals = stop_on_signals()
        self.failure: BaseException | None = None
        """What a `thread` raised, if one did."""
        self._threads: list[threading.Thread] = []
        self._closing: list[_Closes] = []

    @property
    def connected(self) -> str:
        """'connected to ENDPOINTS' and where /metrics is served: how every start line ends."""
        return f"connected to {', '.join(self.endpoints)}{self.config.metrics_note}"

    def closing(self, thing: _C) -> _C:
        """`thing`, closed on exit before the bus (a service: its subscriptions and tokens go first)."""
        self._closing.append(thing)
        return thing

    def report(self, status: Callable[[], str], beat: Callable[[], Heartbeat] | None = None) -> None:
        """Every `status_every` seconds until `stop` is set: print `status()`, publish `beat()`.

        The Heartbeat goes to `inet/<run>/status/<role>/<name>`, best effort (telemetry may drop).
        """
        from common.wire import topics

        while not self.stop.wait(self.config.status_every):
            print(status(), flush=True)
            if beat is not None:
                heartbeat = beat()
                key = topics.status(self.run, heartbeat.role, heartbeat.name)
                self.bus.publish(key, self.credentials.seal(heartbeat), reliable=False)

    def reporter(
        self, status: Callable[[], str], name: str, beat: Callable[[], Heartbeat] | None = None
    ) -> None:
        """`report` in a daemon thread, for a service whose main thread has other work."""
        self._start(threading.Thread(target=self.report, args=(status, beat), name=name, daemon=True))

    def thread(self, work: Callable[[threading.Event], None], name: str) -> None:
        """`work(stop)` in a daemon thread; whatever it raises sets `stop` and is kept in `failure`."""

        def _work() -> None:
            try:
                work(self.stop)
            except BaseException as exc:  # reported by the main thread, which stops everything cleanly
                self.failure = exc
                self.stop.set()

        self._start(threading.Thread(target=_work, name=name, daemon=True))

    def _start(self, thread: threading.Thread) -> None:
        self._threads.append(thread)
        thread.start()

    def raise_failure(self) -> None:
        """Raise what a `thread` raised, if anything (after the host has closed)."""
        if self.failure is not None:
            raise self.failure

    def __enter__(self) -> Host:
        return self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.stop.set()
        for thread in self._threads:
            thread.join()
        self._restore_signals()
        try:
            for thing in reversed(self._closing):
                thing.close()
        finally:
            close_within(self.bus.close, "the bus session")
