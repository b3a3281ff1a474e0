"""The replay service on the bus: transitions in, acks out, samples answered; bad messages only counted."""

from __future__ import annotations

import logging
import queue
import threading

import numpy as np

from common.errors import WireError
from common.wire import topics
from common.wire.bus import Bus, Handle
from common.wire.codec import excerpt
from common.wire.messages import SampleRequest, TransitionBatch
from common.wire.signing import UNAUTHENTICATED, Credentials, owns
from services.host import Rejections
from services.replay.config import MAX_SAMPLE
from services.replay.core import BadBatch, BatchConflict, ReplayCore
from services.replay.limiter import RateLimitTimeout
from services.replay.metrics import ReplayMetrics

log = logging.getLogger(__name__)


CONFLICT_LOG_ACTORS = 1024
"""Actor runs whose first conflict is logged; beyond that conflicts are only counted (a flood of forged
run ids must not grow memory or the log)."""


class ReplayService:
    """Subscribes to the run's transitions and answers sample queries, over any `Bus`.

    Every received TransitionBatch is decoded (a malformed one is rejected and counted by reason),
    queued (at most `queue_size`; beyond that it is dropped unacknowledged, counted as "overloaded",
    and its actor resends it), stored durably by one insert worker, and acknowledged on the actor's
    ack key. Sample queries get a
    SampleBatch once the rate limiter allows it; a query that times out waiting gets an error reply,
    which the learner sees as no answer and asks again. A liveliness token announces the service.

    Args:
        bus: the session.
        run: the training run's name (the key prefix).
        core: the store, journal and limiter.
        name: this replay instance's name (its liveliness token).
        shard: which replay shard of a sharded run it is (its keys end in it); None: the run's only
            replay (docs/services.md, "Replay shards").
        sample_timeout: seconds a sample query waits for the rate limiter.
        insert_timeout: seconds an insert waits for the rate limiter before it is left unacknowledged.
        queue_size: decoded batches waiting for the insert worker.
        max_sample: the most transitions one SampleRequest may ask for; more is refused ("too_many").
        credentials: signs the acks and the sample replies; with trusted keys, a batch must be signed
            by the actor key that owns its `actor_run_id` (`signing.owns`) and a sample request by the
            learner's.
    """

    def __init__(
        self,
        bus: Bus,
        run: str,
        core: ReplayCore,
        *,
        name: str = "replay",
        shard: int | None = None,
        sample_timeout: float = 10.0,
        insert_timeout: float = 10.0,
        seed: int = 0,
        metrics: ReplayMetrics | None = None,
        queue_size: int = 64,
        max_sample: int = MAX_SAMPLE,
        credentials: Credentials = UNAUTHENTICATED,
    ) -> None:
        self.bus = bus
        self.run = run
        self.core = core
        self.sample_timeout = sample_timeout
        self.max_sample = max_sample
        self.credentials = credentials
        self.insert_timeout = insert_timeout
        self.metrics = metrics or ReplayMetrics()
        self.rejected = Rejections(self.metrics.rejected, log)
        """Messages refused, by reason (the codec's, "rate_limited", "overloaded", "too_many", "conflict")."""
        self._conflicted: set[str] = set()
        """Actor runs whose first conflict was logged (bounded by CONFLICT_LOG_ACTORS)."""
        self.acked = 0
        self.served = 0
        """Transitions sent to the learner."""
        self._rng = np.random.default_rng(seed)
        self._waited: dict[str, float] = {}
        # Bus threads only decode and queue: an insert may wait in the rate limiter, and a bus thread
        # held there is one that cannot deliver the learner's sample queries (zenoh has a thread or
        # two per core), so the limiter would wait for samples that cannot arrive. One worker inserts
        # in arrival order; a full queue drops the batch unacknowledged, and its actor resends it.
        self._queue: queue.Queue[tuple[TransitionBatch, bytes] | None] = queue.Queue(maxsize=queue_size)
        self._worker = threading.Thread(target=self._insert_loop, name="replay-inserts", daemon=True)
        self._worker.start()
        self._handles: list[Handle] = [
            bus.subscribe(topics.transitions(run, shard), self._on_transitions),
            bus.declare_queryable(topics.sample(run, shard), self._on_sample),
            bus.declare_token(topics.liveliness(run, "replay", name)),
        ]

    def _on_transitions(self, key: str, payload: bytes) -> None:
        try:
            batch, body, signer = self.credentials.open(payload, TransitionBatch, "actor")
            if self.credentials.authenticated and not owns(signer, batch.actor_run_id):
                raise WireError(
                    "wrong_signer", f"the key {signer} does not own {excerpt(batch.actor_run_id)}"
                )
        except WireError as exc:
            self.rejected.refuse(key, exc)
            return
        try:
            self._queue.put_nowait((batch, body))  # the inner bytes are journaled as received
        except queue.Full:
            self.rejected.record(
                "overloaded",
                "left batch %s/%d unacknowledged: the insert queue is full",
                batch.actor_run_id,
                batch.seq,
                level=logging.INFO,
            )

    def _insert_loop(self) -> None:
        while (item := self._queue.get()) is not None:
            try:
                self._insert(*item)
            except Exception:  # one batch must never stop the worker, and with it every actor
                self.rejected.record("internal", "an insert failed; the worker goes on", level=logging.ERROR)
                log.exception("the failed insert (batch left unacknowledged)")

    def _insert(self, batch: TransitionBatch, payload: bytes) -> None:
        try:
            ack = self.core.insert(batch, timeout=self.insert_timeout, payload=payload)
        except BatchConflict as exc:
            first = batch.actor_run_id not in self._conflicted
            if first and len(self._conflicted) < CONFLICT_LOG_ACTORS:
                self._conflicted.add(batch.actor_run_id)
            self.rejected.record(
                "conflict", "left unacknowledged: %s (logged once per actor run)" if first else None, exc
            )
            return
        except BadBatch as exc:  # a row that cannot be trained on: nothing stored, nothing acked
            self.rejected.record("bad_row", "left unacknowledged: %s", exc)
            return
        except RateLimitTimeout as exc:
            self.rejected.record(
                "rate_limited",
                "left batch %s/%d unacknowledged: %s",
                batch.actor_run_id,
                batch.seq,
                exc,
                level=logging.INFO,
            )
            return
        finally:
            self._gauges()
        # Counted before the ack goes out: whoever holds an ack finds the batch in the metrics too.
        self.metrics.batches.labels("duplicate" if ack.duplicate else "stored").inc()
        self.metrics.inserts.inc(ack.accepted)
        self.bus.publish(topics.acks(self.run, batch.actor_run_id), self.credentials.seal(ack), reliable=True)
        self.acked += 1

    def _gauges(self) -> None:
        """The gauges, and the limiter's waiting time since the last call."""
        store = self.core.store
        self.metrics.size.set(len(store))
        if store.inserted:
            self.metrics.samples_per_insert.set(self.served / store.inserted)
        limiter = self.core.limiter
        if limiter is not None:
            for side, total in limiter.waited.items():
                self.metrics.blocked.labels(side).inc(total - self._waited.get(side, 0.0))
                self._waited[side] = total

    def _on_sample(self, payload: bytes) -> bytes:
        try:
            request = self.credentials.open(payload, SampleRequest, "learner")[0]
        except WireError as exc:
            self.rejected.record(exc.reason)
            raise
        if request.count > self.max_sample:  # before anything is drawn or allocated
            self.rejected.record("too_many")
            raise WireError(
                "bad_field", f"a sample of {request.count}: this replay serves at most {self.max_sample}"
            )
        try:
            drawn = self.core.sample(request.count, self._rng, timeout=self.sample_timeout)
            self.served += request.count
            self.metrics.samples.inc(request.count)
        finally:
            self._gauges()
        return self.credentials.seal(drawn)

    def close(self) -> None:
        """Undeclare everything and close the core's journal; waiting inserts and samples give up first."""
        self.core.release()  # undeclaring waits for running callbacks, which may wait in the limiter
        for handle in self._handles:
            handle.close()
        while True:  # what is still queued was never acknowledged: its actors resend it
            try:
                self._queue.get_nowait()
            except queue.Empty:
                break
        self._queue.put(None)
        self._worker.join()
        self.core.close()
