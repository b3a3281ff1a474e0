"""The replay service's core, without its bus: durable de-duplicated inserts, acks, rate-limited samples.

A TransitionBatch is acknowledged only once it is in the journal (fsynced): the journal record is
the batch's wire encoding as received. A restart replays the journal into the store, so it comes
back with the same contents, counters and de-duplication state; a batch that was being written when
the process died was never acknowledged, and its actor resends it. FIFO eviction in the store lets
the journal drop whole segments whose batches are all evicted.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict, deque
from pathlib import Path

import numpy as np

from common.errors import InstructioNetError
from common.train.replay import ReplayStore
from common.wire.codec import decode, encode
from common.wire.messages import Ack, SampleBatch, TransitionBatch
from services.replay.journal import Journal
from services.replay.limiter import RateLimitTimeout, SamplesPerInsert

DIGESTS = 65536
"""Content digests of the newest batches kept to tell a resend from a conflict (16 B each)."""


class BatchConflict(InstructioNetError, ValueError):
    """A (actor_run_id, seq) already stored arrived again with other content: never acknowledged."""


def batch_digest(batch: TransitionBatch) -> bytes:
    """blake2b-128 of a batch's content (not of its encoding, which another sender may order otherwise)."""
    found = hashlib.blake2b(digest_size=16)
    for t in batch.transitions:
        found.update(t.image + t.click_mask + t.release_mask + t.instruction)
        labels = (t.mode, t.rotation, t.translation, t.shape, t.color, t.button, t.click, t.release)
        ending = (t.policy_version, t.reward, t.terminated, t.truncated, t.gave_up)
        found.update(
            repr((t.episode_id, t.index, t.image_shape, t.phase, t.recolor, labels, ending)).encode()
        )
    for image in batch.instructions:
        found.update(image.digest + image.image)
    return found.digest()


class SeenBatches:
    """Which (actor_run_id, seq) were stored: a low watermark per actor plus the seqs above it."""

    def __init__(self) -> None:
        self._low: dict[str, int] = {}
        self._above: dict[str, set[int]] = {}

    def __contains__(self, key: tuple[str, int]) -> bool:
        actor, seq = key
        return seq < self._low.get(actor, 0) or seq in self._above.get(actor, ())

    def add(self, actor: str, seq: int) -> None:
        """Record a stored batch; contiguous seqs fold into the watermark, so memory stays small."""
        above = self._above.setdefault(actor, set())
        above.add(seq)
        low = self._low.get(actor, 0)
        while low in above:
            above.remove(low)
            low += 1
        self._low[actor] = low

    def settle(self) -> None:
        """After a restart: count each actor's seqs below its oldest journaled one as seen.

        The journal keeps a suffix of what was acknowledged; older batches were evicted long after
        their acks, so their actors will not resend them. Without this the watermark would stay at 0
        and every later seq would be kept in the set.
        """
        for actor, above in self._above.items():
            if above:
                low = max(self._low.get(actor, 0), min(above))
                while low in above:
                    above.remove(low)
                    low += 1
                self._low[actor] = low

    @property
    def actors(self) -> int:
        """Actor runs seen."""
        return len(self._low)


class ReplayCore:
    """Store, journal, de-duplication and rate limiting of the replay service; safe across threads.

    Inserts are serialised among themselves (de-duplication, the limiter and the journal in order);
    the store has its own lock, held only to change or draw from it, so a sampler is never stuck
    behind an insert waiting for the rate limiter, and the other way round.

    Args:
        folder: the service's data folder (the journal lives in `folder/journal`).
        capacity: transitions kept (FIFO).
        limiter: the samples-per-insert limiter, or None for no rate limit.
        sync: fsync each insert before acknowledging it (turn off only in tests of other parts).
        segment_bytes: journal segment size.
    """

    def __init__(
        self,
        folder: str | Path,
        capacity: int,
        limiter: SamplesPerInsert | None = None,
        *,
        sync: bool = True,
        segment_bytes: int = 64 << 20,
    ) -> None:
        self.store = ReplayStore(capacity)
        self.limiter = limiter
        self._insert_lock = threading.Lock()
        self._store_lock = threading.Lock()
        self.seen = SeenBatches()
        self.duplicates = 0
        self.conflicts = 0
        self._digests: OrderedDict[tuple[str, int], bytes] = OrderedDict()
        """(actor_run_id, seq) -> content digest of the newest DIGESTS batches stored."""
        self._records: deque[tuple[int, int]] = deque()
        """(journal record number, store insert count after it) of every batch still journaled."""
        self.journal = Journal(Path(folder) / "journal", segment_bytes=segment_bytes, sync=sync)
        for number, payload in self.journal.records():
            journaled = decode(payload, TransitionBatch)
            self._apply(number, journaled, batch_digest(journaled))
        self.seen.settle()
        self._evict()
        if limiter is not None:
            # The sample count is not journaled: resume with the budget of a learner that was on pace.
            limiter.restore(
                self.store.inserted, int(limiter.ratio * max(self.store.inserted - limiter.min_size, 0))
            )

    def insert(self, batch: TransitionBatch, timeout: float = 30.0, payload: bytes | None = None) -> Ack:
        """Store a batch durably, once; its Ack (a resend is acknowledged again, storing nothing).

        `payload` is the wire encoding the batch was decoded from, journaled as it is (the batch is
        encoded when it is not given).

        Raises:
            RateLimitTimeout: the learner is too far behind to take more within `timeout` seconds;
                nothing was stored or acknowledged, and the actor resends later.
            BatchConflict: that (actor_run_id, seq) is stored with other content (a forger came first,
                or a sender reuses seqs): nothing is stored, and it is not acknowledged as a duplicate,
                so the sender's counters show it.
        """
        digest = batch_digest(batch)
        key = (batch.actor_run_id, batch.seq)
        with self._insert_lock:
            if key in self.seen:
                if self._digests.get(key, digest) != digest:
                    self.conflicts += 1
                    raise BatchConflict(
                        f"batch {batch.actor_run_id}/{batch.seq} is stored with other content"
                    )
                self.duplicates += 1
                return Ack(batch.actor_run_id, batch.seq, 0, True)
            if self.limiter is not None:
                self.limiter.await_insert(len(batch.transitions), timeout)
            number = self.journal.append([encode(batch) if payload is None else payload])
            with self._store_lock:
                self._apply(number, batch, digest)
                self._evict()
        return Ack(batch.actor_run_id, batch.seq, len(batch.transitions), False)

    def sample(self, count: int, rng: np.random.Generator, timeout: float = 30.0) -> SampleBatch:
        """`count` transitions drawn uniformly, once the rate limiter allows them.

        Raises:
            RateLimitTimeout: not enough new data within `timeout` seconds (or below the minimum size),
                or, without a limiter, an empty store.
        """
        if self.limiter is not None:
            self.limiter.await_sample(count, timeout)
        with self._store_lock:
            if not len(self.store):  # only without a limiter, whose minimum size is at least 1
                raise RateLimitTimeout("no transitions stored yet")
            return self.store.sample(count, rng)

    def release(self) -> None:
        """Wake every insert and sample waiting in the rate limiter: they fail (nothing is stored)."""
        if self.limiter is not None:
            self.limiter.close()

    def close(self) -> None:
        """Close the journal."""
        self.journal.close()

    def _apply(self, number: int, batch: TransitionBatch, digest: bytes) -> None:
        self._digests[(batch.actor_run_id, batch.seq)] = digest
        if len(self._digests) > DIGESTS:
            self._digests.popitem(last=False)
        images = {(i.episode_id, i.digest): i for i in batch.instructions}
        for t in batch.transitions:
            self.store.insert(t, images.get((t.episode_id, t.instruction)), source=batch.actor_run_id)
        self.seen.add(batch.actor_run_id, batch.seq)
        self._records.append((number, self.store.inserted))

    def _evict(self) -> None:
        """Let the journal drop batches whose transitions have all left the store."""
        oldest_held = self.store.inserted - len(self.store)
        while self._records and self._records[0][1] <= oldest_held:
            self._records.popleft()
        self.journal.drop_before(self._records[0][0] if self._records else self.journal.next)
