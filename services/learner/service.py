"""The learner service on the bus: samples pulled and trained on, weights published, bad replies counted."""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from concurrent import futures
from concurrent.futures import ThreadPoolExecutor

from common.errors import WireError
from common.policy.network import HEADS
from common.policy.weights import WEIGHTS_MAX_BYTES
from common.train.learner import LearnerCore
from common.train.probe import HeldOutProbe
from common.wire import topics
from common.wire.bus import Bus, Handle
from common.wire.codec import excerpt
from common.wire.messages import SampleBatch, SampleRequest, WeightsAnnouncement
from common.wire.signing import UNAUTHENTICATED, Credentials
from services.config import REPLAY_SHARDS
from services.host import Rejections
from services.learner import shards
from services.learner.config import LOG
from services.learner.metrics import LOSS_HEADS, LearnerMetrics

log = logging.getLogger(__name__)

ACTOR_RUN_ID = re.compile(r".{1,64}-[0-9a-f]{8}")
"""An actor's liveliness token names its run id (services/actor/main.py): anything else is not one."""

MAX_ACTORS = 4096
"""Actor tokens counted at most (a flood of fake tokens must not grow memory without bound)."""

RATE_WINDOW = 5.0
"""Seconds over which inet_learner_samples_per_second is measured."""

TRIAL_GRACE = 0.25
"""Seconds a round waits for a replay shard on trial (it gave nothing last time) once another answered."""

LONGEST_REST = 30.0
"""Seconds a replay shard that keeps giving nothing rests at most between trials (`shards.Rests`)."""


class LearnerService:
    """Asks the replay for batches, trains on them, and publishes weights, over any `Bus`.

    Each round queries `inet/<run>/replay/sample` with a SampleRequest of `batch_size` (a sharded
    run: every shard at once, `shards.split` of it each, the answers merged); a reply that
    does not decode or cannot be trained on is counted in `rejected[reason]` and logged, and no reply
    (the replay is away, empty or rate-limited) means waiting `backoff` seconds, doubling up to
    `max_backoff`, then asking again. Every `publish_every` steps (and once at the start) the weights
    go out on `inet/<run>/weights/data` with a WeightsAnnouncement on `.../weights/announce`; the
    `.../weights/latest` queryable answers any payload with the newest encoded Weights. A liveliness
    token announces the learner; the actors' tokens are counted.

    Args:
        bus: the session.
        run: the training run's name (the key prefix).
        core: the model, optimiser, counters and checkpoint.
        name: this learner's name (its liveliness token).
        batch_size: transitions per request (default: the preset's).
        query_timeout: seconds a sample query waits (longer than the replay's own wait, so that a
            rate-limited replay's answer is not lost on the way).
        backoff, max_backoff: the first and the longest wait after a round without a batch.
        probe: measured at each publication into `heldout` and inet_learner_heldout_accuracy{head}.
        credentials: signs the weights and the sample requests; with trusted keys, sample replies
            must be the replay's.
        replay_shards: the run's replay shards (1: the run's only replay, on the unsharded key). A
            round trains on what the shards that answered sent; a shard that gave nothing rests
            (`shards.Rests`) and, on trial again, holds a round for TRIAL_GRACE at most, so one that
            is away or empty costs the run its share of the data, not its pace.
    """

    def __init__(
        self,
        bus: Bus,
        run: str,
        core: LearnerCore,
        *,
        name: str = "learner",
        batch_size: int | None = None,
        query_timeout: float = 15.0,
        backoff: float = 0.5,
        max_backoff: float = 5.0,
        metrics: LearnerMetrics | None = None,
        probe: HeldOutProbe | None = None,
        credentials: Credentials = UNAUTHENTICATED,
        replay_shards: int = REPLAY_SHARDS,
    ) -> None:
        self.bus = bus
        self.run = run
        self.core = core
        self.batch_size = batch_size or core.config.batch_size
        self.query_timeout = query_timeout
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.metrics = metrics or LearnerMetrics()
        self.rejected = Rejections(self.metrics.rejected, log)
        """Replies refused, by reason (bounded: the codec's reasons)."""
        self.idle_rounds = 0
        """Rounds that trained on nothing (no answer, an empty replay, rejected replies)."""
        self.why = ""
        """Why the last round without training had none (for the log line)."""
        self.published = 0
        self.blocked_seconds = 0.0
        self.figures: dict[str, float] = {}
        """The last step's figures (loss, loss/HEAD, accuracy/HEAD, grad_norm, lr, policy_lag_versions)."""
        self.samples_per_second = 0.0
        self.probe = probe
        self.credentials = credentials
        self._sums: dict[str, list[float]] = {}
        """name -> [sum, steps that reported it] of the losses and accuracies since the last publication."""
        self._frames = 0
        self.replay_shards = topics.check_shards(replay_shards)  # before anything is declared
        self._inserted: dict[int | None, int] = {}
        """Each shard's last `inserted_total` (their sum is the run's frames)."""
        self._rounds = 0
        # Twice the shards: a query left running past its trial's grace must not delay the others.
        self._asking = ThreadPoolExecutor(2 * replay_shards, "learner-sample") if replay_shards > 1 else None
        self._rests = shards.Rests(replay_shards, backoff, LONGEST_REST)
        self._started = time.monotonic()
        self.heldout: dict[str, float] = {}
        """The held-out probe's figures at the last publication (heldout/loss, heldout/accuracy/HEAD)."""
        self._rate_mark = (time.monotonic(), core.samples)
        self._actors: set[str] = set()
        self._actors_lock = threading.Lock()
        self._latest = b""
        self._publish()  # the initial (or restored) version, so weights_latest always has an answer
        self._handles: list[Handle] = [
            bus.declare_queryable(topics.weights_latest(run), self._on_latest),
            bus.declare_token(topics.liveliness(run, "learner", name)),
            bus.subscribe_liveliness(topics.liveliness_all(run, "actor"), self._on_actor),
        ]

    @property
    def actors_alive(self) -> int:
        """Actors whose liveliness token is present."""
        with self._actors_lock:
            return len(self._actors)

    # -- the loop --------------------------------------------------------------------------------

    def serve(self, stop: threading.Event) -> None:
        """Train until `stop` is set; never blocks longer than one query timeout or one backoff."""
        wait = self.backoff
        while not stop.is_set():
            if self.round():
                wait = self.backoff
                continue
            log.warning("%s; asking the replay again in %.1f s", self.why, wait)
            start = time.monotonic()
            stop.wait(wait)
            self._blocked(time.monotonic() - start)
            wait = min(2 * wait, self.max_backoff)

    def round(self) -> bool:
        """Ask for one batch, train on it, publish and checkpoint when due; whether it trained."""
        start = time.monotonic()
        batch = self._fetch()
        self._blocked(time.monotonic() - start)
        if batch is None:
            self.idle_rounds += 1
            return False
        try:
            figures = self.core.step(batch)
        except WireError as exc:
            self.rejected.record(exc.reason, "rejected a sample reply: %s", exc)
            self.why = f"a sample batch was rejected ({exc.reason})"
            self.idle_rounds += 1
            return False
        for row in range(int(figures["skipped_rows"])):  # counted per row, logged (sparsely) once a batch
            self.rejected.record(
                "bad_row",
                None if row else "skipped %d rows of a sample batch: they cannot be trained on",
                int(figures["skipped_rows"]),
            )
        self._export(figures, len(batch.transitions))
        self._frames = sum(self._inserted.values())
        if self.core.should_publish:
            self._publish()
        if self.core.should_checkpoint:
            self.core.save()
        return True

    def _fetch(self) -> SampleBatch | None:
        """One round's batch: the only replay's answer, or the answering shards' merged; None if none."""
        self._rounds += 1
        if self._asking is None:
            batch, self.why = self._ask(None, self.batch_size)
            return batch
        return self._fetch_shards(self._asking)

    def _fetch_shards(self, asking: ThreadPoolExecutor) -> SampleBatch | None:
        """Every shard not resting asked at once for its share; the answers merged (None if none)."""
        ask = self._rests.asked(time.monotonic())
        counts = shards.split(self.batch_size, len(ask), offset=self._rounds)
        pending = {s: asking.submit(self._ask, s, n) for s, n in zip(ask, counts, strict=True) if n}
        steady = [future for shard, future in pending.items() if not self._rests.on_trial(shard)]
        futures.wait(steady)  # each within the query timeout
        # A shard that gave nothing last time holds the round only for the grace, if another answered.
        futures.wait(pending.values(), timeout=TRIAL_GRACE if steady else None)
        got, whys, now = [], [], time.monotonic()
        for shard, future in pending.items():
            batch, why = future.result() if future.done() else (None, "no answer within its trial's grace")
            self._rests.answered(shard, batch is not None, now)
            if batch is None:
                whys.append(f"shard {shard}: {why}")
            else:
                got.append(batch)
        if not got:
            self.why = "; ".join(whys)
            return None
        return shards.merge(got, sum(self._inserted.values()))

    def _ask(self, shard: int | None, count: int) -> tuple[SampleBatch | None, str]:
        """One replay's answer to `count` (None and why, when there is none to train on)."""
        request = self.credentials.seal(SampleRequest(self.core.learner_run_id, count))
        replies = self.bus.query(topics.sample(self.run, shard), request, timeout=self.query_timeout)
        why = "no sample batch came back (no replay, or one below its minimum size or holding the rate)"
        for reply in replies:
            try:
                batch = self.credentials.open(reply, SampleBatch, "replay")[0]
            except WireError as exc:
                self.rejected.record(exc.reason, "rejected a sample reply: %s", exc)
                why = f"a sample reply was rejected ({exc.reason})"
                continue
            if batch.transitions:
                self._inserted[shard] = batch.inserted_total
                return batch, why
            why = "the replay holds no transitions yet"
        return None, why

    def _blocked(self, seconds: float) -> None:
        self.blocked_seconds += seconds
        self.metrics.blocked.inc(seconds)

    # -- weights and metrics ---------------------------------------------------------------------

    def _publish(self) -> None:
        self.core.publish()
        weights = self.core.weights()
        data = self.credentials.seal(weights, max_bytes=WEIGHTS_MAX_BYTES)
        self._latest = data  # before the announcement: whoever hears it and asks gets these
        self.bus.publish(topics.weights(self.run), data, reliable=True)
        announcement = WeightsAnnouncement(weights.learner_run_id, weights.policy_version, len(data))
        self.bus.publish(
            topics.weights_announce(self.run), self.credentials.seal(announcement), reliable=True
        )
        self.published += 1
        self.metrics.weights_published.inc()
        self.metrics.policy_version.set(weights.policy_version)
        log.info("published policy version %d (%d bytes)", weights.policy_version, len(data))
        if self.probe is not None:
            self.heldout = self.probe.measure(self.core.model)
        self._log(weights.policy_version)
        if self.probe is not None:
            for head in HEADS:
                if f"heldout/accuracy/{head}" in self.heldout:
                    self.metrics.heldout_accuracy.labels(head).set(self.heldout[f"heldout/accuracy/{head}"])

    def _log(self, version: int) -> None:
        """One line of `folder/log.jsonl` per publication: the means of the steps since the last one."""
        record: dict[str, float] = {
            "policy_version": version,
            "train_steps": self.core.train_steps,
            "samples": self.core.samples,
            "frames": self._frames,
            "wall_seconds": round(time.monotonic() - self._started, 3),
            **{name: total / count for name, (total, count) in self._sums.items()},
            **self.heldout,
        }
        self._sums = {}
        self.core.folder.mkdir(parents=True, exist_ok=True)
        with open(self.core.folder / LOG, "a", encoding="utf-8") as handle:
            handle.write(json.dumps(record) + "\n")

    def _on_latest(self, payload: bytes) -> bytes:
        return self._latest

    def _on_actor(self, key: str, alive: bool) -> None:
        try:
            _, instance = topics.parse_liveliness(self.run, key)
        except ValueError as exc:
            if alive:  # a refused token's going is not counted again
                self.rejected.record("bad_liveliness", "ignored a liveliness key: %s", exc)
            return
        if not ACTOR_RUN_ID.fullmatch(instance):  # what an actor declares: its run id, name-8 hex
            if alive:
                self.rejected.record(
                    "bad_liveliness", "ignored an actor token that is no run id: %s", excerpt(instance)
                )
            return
        with self._actors_lock:
            if alive and len(self._actors) >= MAX_ACTORS and instance not in self._actors:
                self.rejected.record(
                    "bad_liveliness", "ignored an actor token: %d are counted already", MAX_ACTORS
                )
                return
            (self._actors.add if alive else self._actors.discard)(instance)
            self.metrics.actors_alive.set(len(self._actors))

    def _export(self, figures: dict[str, float], samples: int) -> None:
        self.figures = figures
        for name, value in figures.items():
            if name == "loss" or name.startswith(("loss/", "accuracy/")):
                found = self._sums.setdefault(name, [0.0, 0])
                found[0] += value
                found[1] += 1
        m = self.metrics
        m.train_steps.inc()
        m.samples.inc(samples)
        for head in LOSS_HEADS:
            name = "loss" if head == "total" else f"loss/{head}"
            if name in figures:
                m.loss.labels(head).set(figures[name])
        m.policy_lag.set(figures["policy_lag_versions"])
        now = time.monotonic()
        since, before = self._rate_mark
        if now - since >= RATE_WINDOW:
            self.samples_per_second = (self.core.samples - before) / (now - since)
            m.samples_per_second.set(self.samples_per_second)
            self._rate_mark = (now, self.core.samples)

    def close(self) -> None:
        """Checkpoint, then undeclare everything (call once the loop has stopped)."""
        self.core.save()
        if self._asking is not None:  # a query past its grace ends with the bus, not held for here
            self._asking.shutdown(wait=False, cancel_futures=True)
        for handle in self._handles:
            handle.close()
