"""The samples-per-insert limiter: the ratio holds within its tolerance, both sides wait, timeouts say why."""

from __future__ import annotations

import threading
import time

import pytest

from services.replay.limiter import RateLimitTimeout, SamplesPerInsert


def test_sampling_waits_for_min_size_then_keeps_the_ratio() -> None:
    limiter = SamplesPerInsert(ratio=2.0, min_size=10, tolerance=8)
    assert not limiter.can_sample(1)
    limiter.await_insert(10, timeout=1)
    assert limiter.can_sample(8) and not limiter.can_sample(9)
    limiter.await_sample(8, timeout=1)
    assert not limiter.can_insert(9) and limiter.can_insert(8)  # 8 inserts earn 16 samples: budget 8
    limiter.await_insert(8, timeout=1)
    assert limiter.can_sample(16) and not limiter.can_sample(17)


def test_a_fast_sampler_and_a_fast_inserter_stay_within_tolerance() -> None:
    limiter = SamplesPerInsert(ratio=4.0, min_size=16, tolerance=64)
    errors: list[float] = []

    def insert() -> None:
        for _ in range(200):
            limiter.await_insert(4, timeout=5)
            errors.append(limiter.inserts * 4.0 - limiter.samples - 64)

    def sample() -> None:
        for _ in range(50):
            limiter.await_sample(64, timeout=5)
            errors.append(limiter.inserts * 4.0 - limiter.samples - 64)

    threads = [threading.Thread(target=insert), threading.Thread(target=sample)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert limiter.samples == 3200 and limiter.inserts == 800
    assert max(abs(e) for e in errors) <= 64 + 16


def test_timeouts_say_what_was_waited_for() -> None:
    limiter = SamplesPerInsert(ratio=1.0, min_size=4, tolerance=2)
    with pytest.raises(RateLimitTimeout, match="3 samples: 0 inserted, 0 sampled, ratio 1, min size 4"):
        limiter.await_sample(3, timeout=0.05)
    limiter.await_insert(6, timeout=1)
    with pytest.raises(RateLimitTimeout, match="1 inserts"):
        limiter.await_insert(1, timeout=0.05)


def test_restore_and_bad_settings() -> None:
    limiter = SamplesPerInsert(ratio=2.0, min_size=4, tolerance=4)
    limiter.restore(inserts=100, samples=190)
    assert limiter.can_sample(2) and not limiter.can_sample(7)
    with pytest.raises(ValueError, match="ratio > 0"):
        SamplesPerInsert(ratio=0, min_size=1, tolerance=1)


def test_closing_wakes_a_waiter_at_once_and_refuses_later_waits() -> None:
    limiter = SamplesPerInsert(2.0, min_size=4, tolerance=0)
    failed: list[str] = []

    def wait() -> None:
        try:
            limiter.await_sample(1, timeout=30)
        except RateLimitTimeout as exc:
            failed.append(str(exc))

    waiter = threading.Thread(target=wait)
    started = time.monotonic()
    waiter.start()
    time.sleep(0.05)
    limiter.close()
    waiter.join(timeout=5)
    assert time.monotonic() - started < 5 and failed and "closed" in failed[0]
    with pytest.raises(RateLimitTimeout, match="closed"):
        limiter.await_insert(100, timeout=30)
