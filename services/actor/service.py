"""The actor on the bus: transitions out until acknowledged, acks and weights in, bad messages counted."""

from __future__ import annotations

import logging
import queue
import threading
import time

from common.errors import WireError
from common.policy.weights import WEIGHTS_MAX_BYTES
from common.rollout.episode import Step
from common.wire import topics
from common.wire.bus import Bus, Handle
from common.wire.messages import Ack, Weights
from common.wire.signing import UNAUTHENTICATED, Credentials
from services.actor.core import ActorCore
from services.actor.metrics import ActorMetrics
from services.config import REPLAY_SHARDS
from services.host import Rejections

log = logging.getLogger(__name__)


class ActorService:
    """An ActorCore on any `Bus`.

    Bus callbacks only decode and hand over (acks to a queue, the newest weights to a slot); the
    stepping thread (`run_until` or `step`) applies them between ticks, so the outbox and the model are
    touched by one thread only. A batch is published as it fills and resent by the outbox until its
    Ack comes, so a replay that is down or restarting loses nothing; while the outbox is full the actor
    waits (counted as blocked time) instead of stepping. On start it queries the learner's newest
    weights once (a late joiner acts with the current policy at once), then follows the weights key.

    Args:
        bus: the session.
        run: the training run's name (the key prefix).
        core: the pool, mixture and outbox.
        metrics: where the counters go.
        weights_timeout: seconds the first weights query waits.
        wait: seconds to sleep when blocked, before looking for acks again.
        max_bytes: the decode limit for weights (larger ones are refused as `too_large`).
        credentials: signs the batches; with trusted keys, acks must be the replay's and weights the
            learner's (others are refused as `unsigned`, `bad_signature` or `wrong_signer`).
        replay_shards: the run's replay shards; batches (and their resends) go to the shard the
            actor's run id hashes to (`topics.shard_of`).
    """

    def __init__(
        self,
        bus: Bus,
        run: str,
        core: ActorCore,
        *,
        metrics: ActorMetrics | None = None,
        weights_timeout: float = 5.0,
        wait: float = 0.05,
        max_bytes: int = WEIGHTS_MAX_BYTES,
        credentials: Credentials = UNAUTHENTICATED,
        replay_shards: int = REPLAY_SHARDS,
    ) -> None:
        self.bus = bus
        self.run = run
        self.core = core
        self.metrics = metrics or ActorMetrics()
        self.wait = wait
        self.max_bytes = max_bytes
        self.credentials = credentials
        self.rejected = Rejections(self.metrics.rejected, log)
        """Messages refused, by reason (the codec's bounded reasons)."""
        self._acks: queue.SimpleQueue[Ack] = queue.SimpleQueue()
        self._weights: Weights | None = None
        self._weights_lock = threading.Lock()
        self._blocked_since: float | None = None
        self._last_wait_log = 0.0
        self._dropped: dict[str, int] = {}
        """The outbox's dropped-row counts already exported."""
        actor = core.outbox.actor_run_id
        self.shard = topics.shard_of(actor, replay_shards)
        self._transitions = topics.transitions(run, self.shard)
        self._handles: list[Handle] = [
            bus.subscribe(topics.acks(run, actor), self._on_ack),
            bus.subscribe(topics.weights(run), self._on_weights),
            bus.declare_token(topics.liveliness(run, "actor", actor)),
        ]
        for reply in bus.query(topics.weights_latest(run), timeout=weights_timeout):
            self._on_weights(topics.weights_latest(run), reply)
        if self._weights is None:
            log.info("no weights from a learner yet: the expert acts until the first version arrives")
        self._apply()

    def _on_ack(self, key: str, payload: bytes) -> None:
        try:
            self._acks.put(self.credentials.open(payload, Ack, "replay")[0])
        except WireError as exc:
            self.rejected.refuse(key, exc)

    def _on_weights(self, key: str, payload: bytes) -> None:
        try:
            weights = self.credentials.open(payload, Weights, "learner", max_bytes=self.max_bytes)[0]
            self.core.check_offer(weights.policy_version)  # a forged version 1e9 must not fill the slot
        except WireError as exc:
            self.rejected.refuse(key, exc)
            return
        with self._weights_lock:  # the newest version wins; the stepping thread takes it
            if self._weights is None or weights.policy_version > self._weights.policy_version:
                self._weights = weights

    def _apply(self) -> None:
        """Acks into the outbox, and the newest weights into the core."""
        while True:
            try:
                ack = self._acks.get_nowait()
            except queue.Empty:
                break
            if self.core.outbox.ack(ack):
                self.metrics.batches.labels("acked").inc()
        with self._weights_lock:
            weights, self._weights = self._weights, None
        if weights is not None:
            try:
                loaded = self.core.load_weights(weights)
            except WireError as exc:
                self.rejected.refuse(topics.weights(self.run), exc)
                return
            if loaded:
                self.metrics.weights_loaded.inc()
                log.info(
                    "acting with policy version %d of %s", weights.policy_version, weights.learner_run_id
                )

    def step(self, now: float | None = None) -> bool:
        """Apply what arrived, tick once and send; False when blocked on a full outbox (nothing stepped)."""
        now = time.monotonic() if now is None else now
        self._apply()
        tick = self.core.tick(now)
        for batch in tick.batches:
            self.bus.publish(self._transitions, self.credentials.seal(batch), reliable=True)
            self.metrics.batches.labels("sent").inc()
        for batch in self.core.outbox.due(now):
            self.bus.publish(self._transitions, self.credentials.seal(batch), reliable=True)
            self.metrics.batches.labels("resent").inc()
        self._count(tick.steps)
        if tick.steps:
            self._blocked_since = None
            return True
        if self._blocked_since is None:
            self._blocked_since = now
        elif now - self._last_wait_log >= 10.0:
            self._last_wait_log = now
            log.warning(
                "waiting %.0f s for the replay to acknowledge %d batches (is it running? Or is it "
                "holding inserts back until the learner has sampled enough, its samples-per-insert?)",
                now - self._blocked_since,
                len(self.core.outbox),
            )
        return False

    def _count(self, steps: list[Step]) -> None:
        m = self.metrics
        m.env_steps.inc(len(steps))
        for step in steps:
            m.expert_seconds.observe(step.expert_seconds)
            if step.last:
                m.episodes.inc()
                m.early_terminations.inc(step.gave_up)
        m.pending.set(len(self.core.outbox))
        m.policy_version.set(self.core.policy_version)
        for field, total in self.core.outbox.dropped.items():
            m.dropped_rows.labels(field).inc(total - self._dropped.get(field, 0))
            self._dropped[field] = total

    def run_until(self, stop: threading.Event) -> None:
        """Step until `stop` is set; while blocked, sleep `wait` seconds between looks."""
        while not stop.is_set():
            if not self.step():
                started = time.monotonic()
                stop.wait(self.wait)
                self.metrics.blocked.inc(time.monotonic() - started)

    def close(self) -> None:
        """Undeclare everything (the liveliness token vanishes)."""
        for handle in self._handles:
            handle.close()
