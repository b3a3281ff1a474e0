"""The samples-per-insert rate limiter: keeps the learner and the actors at the ratio a preset sets."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from common.errors import InstructioNetError


class RateLimitTimeout(InstructioNetError, TimeoutError):
    """A sampler or an inserter waited longer than its timeout for the other side."""


class SamplesPerInsert:
    """Blocks samplers that run ahead of inserts, and inserters that run ahead of samples.

    The budget after I inserts and S samples is r * (I - min_size) - S: what the learner may still draw
    at the ratio r. Sampling waits until `min_size` transitions are in and while it would take the
    budget below -tolerance; inserting waits while it would take the budget above +tolerance (a
    learner that falls behind holds the actors back rather than letting data pass unseen), except
    while the store is still filling to `min_size`. `tolerance` (in samples) is the slack either side
    may run ahead, so neither stalls on every call; it must cover one sample batch (Reverb's
    SampleToInsertRatio works the same way).

    Args:
        ratio: samples per inserted transition (TrainConfig.samples_per_insert).
        min_size: inserts before the first sample.
        tolerance: slack in samples, at least one batch.
    """

    def __init__(self, ratio: float, min_size: int, tolerance: float) -> None:
        if ratio <= 0 or min_size < 1 or tolerance < 0:
            raise ValueError(
                f"need ratio > 0, min_size >= 1, tolerance >= 0; got {ratio}, {min_size}, {tolerance}"
            )
        self.ratio = float(ratio)
        self.min_size = int(min_size)
        self.tolerance = float(tolerance)
        self.inserts = 0
        self.samples = 0
        self.waited = {"insert": 0.0, "sample": 0.0}
        """Seconds each side has spent waiting (the services export them)."""
        self._cond = threading.Condition()
        self._closed = False

    def close(self) -> None:
        """Wake every waiter with RateLimitTimeout, now and from now on (the service is stopping)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    def restore(self, inserts: int, samples: int) -> None:
        """Set the counters (after a restart, from the durable store)."""
        with self._cond:
            self.inserts, self.samples = int(inserts), int(samples)
            self._cond.notify_all()

    def _budget(self, inserts: int, samples: int) -> float:
        return inserts * self.ratio - samples - self.min_size * self.ratio

    def can_sample(self, n: int) -> bool:
        """Whether `n` samples may be drawn now: min_size is in and the budget stays >= -tolerance."""
        return (
            self.inserts >= self.min_size and self._budget(self.inserts, self.samples + n) >= -self.tolerance
        )

    def can_insert(self, n: int) -> bool:
        """Whether `n` transitions may be inserted now: the budget stays <= tolerance (or still filling)."""
        if self.inserts + n <= self.min_size:
            return True
        return self._budget(self.inserts + n, self.samples) <= self.tolerance

    def await_sample(self, n: int, timeout: float) -> None:
        """Wait until `n` samples may be drawn, then count them; RateLimitTimeout after `timeout` s."""
        self._wait(lambda: self.can_sample(n), timeout, f"{n} samples", "sample")
        with self._cond:
            self.samples += n
            self._cond.notify_all()

    def await_insert(self, n: int, timeout: float) -> None:
        """Wait until `n` inserts are allowed, then count them; RateLimitTimeout after `timeout` s."""
        self._wait(lambda: self.can_insert(n), timeout, f"{n} inserts", "insert")
        with self._cond:
            self.inserts += n
            self._cond.notify_all()

    def _wait(self, ready: Callable[[], bool], timeout: float, what: str, side: str) -> None:
        start = time.monotonic()
        deadline = start + timeout
        with self._cond:
            try:
                while not ready():
                    if self._closed:
                        raise RateLimitTimeout(f"the rate limiter was closed while waiting for {what}")
                    left = deadline - time.monotonic()
                    if left <= 0:
                        raise RateLimitTimeout(
                            f"waited {timeout:g} s for {what}: {self.inserts} inserted, {self.samples} "
                            f"sampled, ratio {self.ratio:g}, min size {self.min_size}"
                        )
                    self._cond.wait(left)
            finally:
                self.waited[side] += time.monotonic() - start
