"""The evaluator on the bus: weights in, an evaluation every V versions, reports out; bad input counted."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Protocol

from common.errors import WireError
from common.policy.weights import WEIGHTS_MAX_BYTES, check_version
from common.wire import topics
from common.wire.bus import Bus, Handle
from common.wire.messages import EvalReport, Weights
from common.wire.signing import UNAUTHENTICATED, Credentials
from services.evaluator.core import EvaluationCancelled
from services.evaluator.metrics import EvaluatorMetrics
from services.host import Rejections

log = logging.getLogger(__name__)


class Evaluates(Protocol):
    """What the service needs of its core (`EvaluatorCore`; tests pass a gated one)."""

    @property
    def last_version(self) -> int | None:
        """The last version evaluated before this start (its results table's last row), or None."""

    def evaluate(self, weights: Weights, stop: Callable[[], bool] | None = None) -> EvalReport:
        """Evaluate one version (see EvaluatorCore.evaluate)."""


class EvaluatorService:
    """An evaluator core on any `Bus`.

    The bus callback only decodes weights (a malformed message is rejected and counted by reason)
    and keeps the newest version in one slot; a worker thread evaluates, so a slow evaluation never
    holds up the bus. On start the worker asks the learner's `weights_latest` once (a late joiner
    evaluates the current policy at once); then it evaluates the first version it gets and after
    that each version at least `every` above the last one evaluated; versions that arrive during an
    evaluation are superseded by the newest. Each report is published on the run's eval_reports key.
    A restart on the same results table continues after its last row.

    Args:
        bus: the session.
        run: the training run's name (the key prefix).
        core: evaluates one Weights message.
        every: V, the version step between evaluations.
        name: this instance's name (its liveliness token).
        metrics: where the counters go.
        weights_timeout: seconds the start-up weights query waits.
        max_bytes: the decode limit of a Weights message.
        credentials: signs the reports; with trusted keys, weights must be the learner's.
    """

    def __init__(
        self,
        bus: Bus,
        run: str,
        core: Evaluates,
        *,
        every: int = 1,
        name: str = "evaluator",
        metrics: EvaluatorMetrics | None = None,
        weights_timeout: float = 5.0,
        max_bytes: int = WEIGHTS_MAX_BYTES,
        credentials: Credentials = UNAUTHENTICATED,
    ) -> None:
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.bus = bus
        self.run = run
        self.core = core
        self.every = every
        self.metrics = metrics or EvaluatorMetrics()
        self.weights_timeout = weights_timeout
        self.max_bytes = max_bytes
        self.credentials = credentials
        self.rejected = Rejections(self.metrics.rejected, log)
        """Messages refused, by reason (the codec's bounded reasons)."""
        self.evaluations = 0
        self.failures = 0
        self.last_report: EvalReport | None = None
        self.last_version: int | None = core.last_version
        """The last version evaluated (also by an earlier run on the same results table)."""
        self._pending: Weights | None = None
        self._last_learner: str | None = None
        """The learner run whose version was evaluated last (None: none in this process)."""
        self._warned: set[str] = set()
        """Learner runs already warned about (their versions are below the last one evaluated)."""
        self._wake = threading.Condition()
        self._closing = threading.Event()
        self._subscription: Handle = bus.subscribe(topics.weights(run), self._on_weights)
        self._token: Handle = bus.declare_token(topics.liveliness(run, "evaluator", name))
        self._worker = threading.Thread(target=self._work, name=f"evaluator:{name}", daemon=True)
        self._worker.start()

    @property
    def pending(self) -> int | None:
        """The version waiting for its turn (None: none)."""
        pending = self._pending
        return None if pending is None else pending.policy_version

    def _on_weights(self, key: str, payload: bytes) -> None:
        try:
            weights = self.credentials.open(payload, Weights, "learner", max_bytes=self.max_bytes)[0]
            pending = self._pending
            held = self.last_version if pending is None else pending.policy_version
            check_version(held, weights.policy_version)  # a forged 1e9 would be "resumed after" forever
        except WireError as exc:
            self.rejected.refuse(key, exc)
            return
        version = weights.policy_version
        with self._wake:
            if self.last_version is not None and version <= self.last_version:
                self._ignore(weights, self.last_version)
                return
            if self._pending is None or version > self._pending.policy_version:
                self._pending = weights
                self._wake.notify()

    def _ignore(self, weights: Weights, last: int) -> None:
        """A version at or below `last`, the last one evaluated: old news, or a learner started afresh."""
        version, learner = weights.policy_version, weights.learner_run_id
        # A learner resumed on its folder never publishes below what it published: a lower version
        # from another learner process than the one last evaluated is a new lineage.
        if version == last or learner == self._last_learner or learner in self._warned:
            log.debug("ignored policy version %d: version %d was evaluated", version, last)
            return
        self._warned.add(learner)  # once per learner process: it publishes many such versions
        log.warning(
            "ignoring policy version %d of %s and what follows until it passes version %d, the last one "
            "evaluated here: did a learner start afresh? Give the evaluator a new --dir for a new run",
            version,
            learner,
            last,
        )

    def _due(self) -> bool:
        pending, last = self._pending, self.last_version
        return pending is not None and (last is None or pending.policy_version >= last + self.every)

    def _work(self) -> None:
        key = topics.weights_latest(self.run)
        for reply in self.bus.query(key, timeout=self.weights_timeout):
            self._on_weights(key, reply)
        while True:
            with self._wake:
                while not self._closing.is_set() and not self._due():
                    self._wake.wait()
                if self._closing.is_set():
                    return
                weights, self._pending = self._pending, None
            assert weights is not None  # _due() holds
            self._evaluate(weights)

    def _evaluate(self, weights: Weights) -> None:
        version = weights.policy_version
        started = time.monotonic()
        try:
            report = self.core.evaluate(weights, stop=self._closing.is_set)
        except WireError as exc:  # weights that decode but build no model
            self.rejected.refuse(topics.weights(self.run), exc)
            return
        except EvaluationCancelled as exc:
            log.info("evaluation of policy version %d %s", version, exc)
            return
        except Exception:  # one version that cannot be evaluated must not end the service
            self.failures += 1
            self.metrics.failures.inc()
            log.exception("evaluation of policy version %d failed", version)
            return
        seconds = time.monotonic() - started
        with self._wake:
            self.last_version = version
            self._last_learner = weights.learner_run_id
            self.last_report = report
            self.evaluations += 1
        self.metrics.evaluated(report, seconds)
        self.bus.publish(topics.eval_reports(self.run), self.credentials.seal(report), reliable=True)
        log.info(
            "policy version %d of %s: f1b %.3f f1e %.3f f1a %.3f aed %.3f over %d episodes in %.1f s",
            version,
            weights.learner_run_id,
            report.f1b,
            report.f1e,
            report.f1a,
            report.aed,
            report.episodes,
            seconds,
        )

    def close(self, timeout: float = 60.0) -> None:
        """Stop receiving, let a running evaluation stop after its current episode, undeclare everything."""
        self._subscription.close()
        with self._wake:
            self._closing.set()
            self._wake.notify()
        self._worker.join(timeout)
        if self._worker.is_alive():
            log.warning("the evaluation did not stop within %.0f s; leaving it", timeout)
        self._token.close()
