"""The actor outbox: numbered transition batches, kept until the replay acknowledges them, resent."""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

from common.errors import BadRowError
from common.rollout.episode import Step
from common.train.transitions import batch_from_steps
from common.wire.messages import Ack, TransitionBatch
from common.wire.validate import check_rows

log = logging.getLogger(__name__)


@dataclass
class _Pending:
    batch: TransitionBatch
    due: float
    wait: float
    sends: int


MAX_PENDING = 8
"""Unacknowledged batches before the actor waits. An ack takes milliseconds, so 8 keeps a free-running
actor busy; a bound this small matters when the replay holds inserts back for the learner (its
samples-per-insert limiter): every batch waiting here is data from an ever older policy, and 64 batches
of 64 at the CPU demo's 4 inserts/s were a quarter of an hour behind."""


class Outbox:
    """Batches numbered (actor_run_id, seq) from 0, each kept until its Ack and resent when it is due.

    A batch is first due `resend_after` seconds after it is sent; every resend doubles the wait, up to
    `max_backoff`, so a replay that is down is not flooded and one that is back gets everything again.
    When `max_pending` batches wait unacknowledged, `full` tells the actor to stop stepping (backpressure)
    instead of piling up memory; nothing is ever dropped.

    Args:
        actor_run_id: this actor process's id (a restart takes a new one).
        resend_after: seconds before the first resend.
        max_backoff: the longest wait between resends.
        max_pending: unacknowledged batches before `full`.
    """

    def __init__(
        self,
        actor_run_id: str,
        resend_after: float = 2.0,
        max_backoff: float = 30.0,
        max_pending: int = MAX_PENDING,
    ) -> None:
        if resend_after <= 0 or max_backoff < resend_after or max_pending < 1:
            raise ValueError("need resend_after > 0, max_backoff >= resend_after and max_pending >= 1")
        self.actor_run_id = actor_run_id
        self.resend_after = resend_after
        self.max_backoff = max_backoff
        self.max_pending = max_pending
        self.next_seq = 0
        self.acked = 0
        self.resends = 0
        self.dropped: Counter[str] = Counter()
        """Rows left out of batches because the replay would refuse them, by field (`check_rows`)."""
        self._pending: dict[int, _Pending] = {}

    def __len__(self) -> int:
        """Batches sent and not yet acknowledged."""
        return len(self._pending)

    @property
    def full(self) -> bool:
        """Whether the actor should wait for acknowledgements before making more."""
        return len(self._pending) >= self.max_pending

    def add(self, steps: Sequence[Step], now: float) -> TransitionBatch | None:
        """Number the steps as the next batch, keep it until acknowledged, and return it to send.

        A row that cannot be trained on (`check_rows`, the replay's own check) is left out, logged and
        counted in `dropped`: the replay refuses a whole batch for one such row and never acknowledges
        it, so a batch that kept it would be resent forever, and `max_pending` of them would stop the
        actor. None when no row is left.
        """
        batch = self._trainable(batch_from_steps(self.actor_run_id, self.next_seq, steps))
        if batch is None:
            return None
        self._pending[self.next_seq] = _Pending(batch, now + self.resend_after, self.resend_after, 1)
        self.next_seq += 1
        return batch

    def _trainable(self, batch: TransitionBatch) -> TransitionBatch | None:
        rows = list(batch.transitions)
        while rows:
            try:
                check_rows(rows, batch.instructions)
                break
            except BadRowError as exc:
                self.dropped[exc.field] += 1
                # The first of each field at error, the rest at debug: one fault can hit every step.
                level = logging.ERROR if self.dropped[exc.field] == 1 else logging.DEBUG
                log.log(level, "left out of batch %d, the replay would refuse it: %s", self.next_seq, exc)
                del rows[exc.row]
        if not rows:
            return None
        if len(rows) == len(batch.transitions):
            return batch
        used = {(t.episode_id, t.instruction) for t in rows}
        images = tuple(i for i in batch.instructions if (i.episode_id, i.digest) in used)
        return TransitionBatch(batch.actor_run_id, batch.seq, tuple(rows), images)

    def ack(self, ack: Ack) -> bool:
        """Forget an acknowledged batch; False for an ack of another actor run or an unknown seq."""
        if ack.actor_run_id != self.actor_run_id or self._pending.pop(ack.seq, None) is None:
            return False
        self.acked += 1
        return True

    def due(self, now: float) -> list[TransitionBatch]:
        """The batches to send again now (oldest first); each one's next wait doubles."""
        found = []
        for seq in sorted(self._pending):
            item = self._pending[seq]
            if item.due <= now:
                item.wait = min(2 * item.wait, self.max_backoff)
                item.due = now + item.wait
                item.sends += 1
                self.resends += 1
                found.append(item.batch)
        return found
