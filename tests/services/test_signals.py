"""Service processes stop on a signal's event, restore the old handlers, and bound a session's close."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from services.signals import close_within, stop_on_signals, unclosed


def test_a_signal_sets_the_event_and_restore_puts_the_old_handlers_back() -> None:
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    stop, restore = stop_on_signals()
    try:
        assert not stop.is_set()
        os.kill(os.getpid(), signal.SIGTERM)
        assert stop.wait(5)
    finally:
        restore()
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_a_close_that_hangs_is_left_behind_after_its_time(capsys: pytest.CaptureFixture[str]) -> None:
    release = threading.Event()
    start = time.monotonic()
    assert not close_within(release.wait, "the test session", seconds=0.2)
    assert time.monotonic() - start < 2.0
    assert "the test session did not close within 0.2 s" in capsys.readouterr().err
    assert "the test session" in unclosed()  # the process must leave without zenoh's exit hook
    release.set()


def test_a_close_in_time_returns_true_and_what_it_raised_is_raised() -> None:
    closed: list[bool] = []
    assert close_within(lambda: closed.append(True), "a session", seconds=5.0) and closed
    assert "a session" not in unclosed()

    def broken() -> None:
        raise RuntimeError("link reset")

    with pytest.raises(RuntimeError, match="link reset"):
        close_within(broken, "a session", seconds=5.0)
