"""Stopping a service process cleanly: SIGINT and SIGTERM set an event the main loop waits on."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType


def stop_on_signals() -> tuple[threading.Event, Callable[[], None]]:
    """An event that SIGINT or SIGTERM sets from now on, and a function putting the old handlers back."""
    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    return stop, restore
