"""The replay service's core, without its bus: durable de-duplicated inserts, acks, rate-limited samples.

A TransitionBatch is checked first, every row (`common.wire.validate`): one row that cannot be
trained on refuses the whole batch, which is neither journaled nor acknowledged (`BadBatch`). A
batch is acknowledged only once it is in the journal (fsynced): the journal record is the batch's
wire encoding as received. A restart replays the journal into the store, so it comes
back with the same contents, counters and de-duplication state; a batch that was being written when
the process died was never acknowledged, and its actor resends it. FIFO eviction in the store lets
the journal drop whole segments whose batches are all evicted. A journaled record that does not
decode, or fails the check (written by an older version), is quarantined at open:
skipped, logged with its segment and offset, and copied aside within a budget (`Quarantine`).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import threading
from collections import OrderedDict, deque
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from common.errors import BadRowError, InstructioNetError, WireError
from common.train.replay import ReplayStore
from common.wire.codec import decode, encode, excerpt
from common.wire.messages import Ack, SampleBatch, TransitionBatch
from common.wire.validate import Limits, check_rows
from services.replay.journal import Journal, Record
from services.replay.limiter import RateLimitTimeout, SamplesPerInsert

log = logging.getLogger(__name__)

DIGESTS = 65536
"""Content digests of the newest batches kept to tell a resend from a conflict (16 B each)."""

QUARANTINE_FILES = 256
"""Bad journal records the quarantine folder keeps at most (beyond: logged and counted, not copied)."""

QUARANTINE_BYTES = 256 << 20
"""Bytes the quarantine folder holds at most, so a journal full of garbage cannot fill the disk twice."""

QUARANTINE_LOG = 16
"""Quarantined records logged one line each at an open; the rest are summed up in one line."""


class BatchConflict(InstructioNetError, ValueError):
    """A (actor_run_id, seq) already stored arrived again with other content: never acknowledged."""


class BadBatch(InstructioNetError, ValueError):
    """A batch with a row that cannot be trained on (`common.wire.validate`): never acknowledged.

    Nothing of it is stored or journaled, so the sender's counters show it unacknowledged.

    Attributes:
        row, field: the first row at fault and its field (`BadRowError`).
    """

    def __init__(self, row: int, field: str, message: str) -> None:
        self.row = row
        self.field = field
        super().__init__(message)


class Quarantine:
    """Bad journal records copied aside as `<segment>-<offset>.bin` in `folder`, within a budget.

    What the folder already holds (from earlier opens) counts against the budget; a record already
    there (the journal still holds it) is not copied again.

    Args:
        folder: where the copies go (created at the first one).
        max_files, max_bytes: the budget; a record that does not fit is logged and counted, not copied.
    """

    def __init__(
        self, folder: Path, max_files: int = QUARANTINE_FILES, max_bytes: int = QUARANTINE_BYTES
    ) -> None:
        self.folder = folder
        self.max_files = max_files
        self.max_bytes = max_bytes
        held = list(folder.glob("*.bin")) if folder.is_dir() else []
        self.files = len(held)
        self.bytes = sum(path.stat().st_size for path in held)

    def keep(self, record: Record) -> str:
        """Copy a record's payload aside (unless the budget is spent); what became of it, for the log."""
        path = self.folder / f"{record.segment.stem}-{record.offset}.bin"
        if path.exists():
            return f"already in {path}"
        if self.files >= self.max_files or self.bytes + len(record.payload) > self.max_bytes:
            return (
                f"not copied: the quarantine holds {self.files} files, {self.bytes} bytes "
                f"(at most {self.max_files}, {self.max_bytes})"
            )
        partial = path.with_suffix(".part")
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            partial.write_bytes(record.payload)
            os.replace(partial, path)
        except OSError as exc:  # a full disk must not stop the restore
            with contextlib.suppress(OSError):
                partial.unlink(missing_ok=True)
            return f"not copied: {exc}"
        self.files += 1
        self.bytes += len(record.payload)
        return f"copied to {path}"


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
        limits: what a row must hold to be stored (`common.wire.validate.Limits`; the default is the
            widest any run has).
        quarantine: where bad journal records go at open (default: `folder/quarantine`, the default
            budget).
        mode_weights: the store's sampling weights by mode (`ReplayStore`; None: uniform).
    """

    def __init__(
        self,
        folder: str | Path,
        capacity: int,
        limiter: SamplesPerInsert | None = None,
        *,
        sync: bool = True,
        segment_bytes: int = 64 << 20,
        limits: Limits | None = None,
        quarantine: Quarantine | None = None,
        mode_weights: Mapping[int, float] | None = None,
    ) -> None:
        self.store = ReplayStore(capacity, mode_weights)
        self.limiter = limiter
        self.limits = Limits() if limits is None else limits
        self._insert_lock = threading.Lock()
        self._store_lock = threading.Lock()
        self.seen = SeenBatches()
        self.duplicates = 0
        self.conflicts = 0
        self.refused = 0
        """Batches refused for a row that cannot be trained on (`BadBatch`)."""
        self.quarantined = 0
        """Journal records quarantined at open."""
        self._digests: OrderedDict[tuple[str, int], bytes] = OrderedDict()
        """(actor_run_id, seq) -> content digest of the newest DIGESTS batches stored."""
        self._records: deque[tuple[int, int]] = deque()
        """(journal record number, store insert count after it) of every batch still journaled."""
        self.journal = Journal(Path(folder) / "journal", segment_bytes=segment_bytes, sync=sync)
        self._restore(Quarantine(Path(folder) / "quarantine") if quarantine is None else quarantine)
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
            BadBatch: a row that cannot be trained on under `limits`: nothing of the batch is stored
                or acknowledged. Checked before anything else.
        """
        try:
            check_rows(batch.transitions, batch.instructions, self.limits)
        except BadRowError as exc:
            with self._insert_lock:
                self.refused += 1
            raise BadBatch(
                exc.row,
                exc.field,
                f"batch {excerpt(batch.actor_run_id)}/{batch.seq}, field {exc.field}: {exc}",
            ) from None
        digest = batch_digest(batch)
        key = (batch.actor_run_id, batch.seq)
        with self._insert_lock:
            if key in self.seen:
                if self._digests.get(key, digest) != digest:
                    self.conflicts += 1
                    raise BatchConflict(
                        f"batch {excerpt(batch.actor_run_id)}/{batch.seq} is stored with other content"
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
        """`count` transitions drawn (uniformly, or by `mode_weights`), once the rate limiter allows them.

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

    def _restore(self, quarantine: Quarantine) -> None:
        """Replay the journal into the store; quarantine each record that does not decode or check."""
        for record in self.journal.located():
            try:
                journaled = decode(record.payload, TransitionBatch)
                check_rows(journaled.transitions, journaled.instructions, self.limits)
            except (WireError, BadRowError) as exc:
                self.quarantined += 1
                if self.quarantined <= QUARANTINE_LOG:
                    log.warning(
                        "quarantined journal record %d (%s, byte %d, %d bytes): %s; %s",
                        record.number,
                        record.segment.name,
                        record.offset,
                        len(record.payload),
                        str(exc)[:200],
                        quarantine.keep(record),
                    )
                else:
                    quarantine.keep(record)
                continue
            self._apply(record.number, journaled, batch_digest(journaled))
        if self.quarantined > QUARANTINE_LOG:
            log.warning(
                "quarantined %d journal records in all (%d not logged one by one); the quarantine in %s "
                "holds %d files, %d bytes",
                self.quarantined,
                self.quarantined - QUARANTINE_LOG,
                quarantine.folder,
                quarantine.files,
                quarantine.bytes,
            )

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
