"""Service processes stop on SIGINT and SIGTERM by an event, and put the old handlers back."""

from __future__ import annotations

import os
import signal

from services.signals import stop_on_signals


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
