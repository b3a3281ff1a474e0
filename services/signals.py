"""Stopping a service process cleanly: SIGINT and SIGTERM set an event the main loop waits on."""

from __future__ import annotations

import signal
import sys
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


CLOSE_SECONDS = 10.0
"""How long a process waits for its zenoh session to close before it exits without it."""

_unclosed: list[str] = []
"""What `close_within` gave up on in this process (a fact about the process: read by `unclosed`)."""


def unclosed() -> tuple[str, ...]:
    """What did not close within its time in this process, in order; empty if everything closed."""
    return tuple(_unclosed)


def close_within(close: Callable[[], None], what: str, seconds: float = CLOSE_SECONDS) -> bool:
    """Call `close` in a daemon thread and wait at most `seconds`; False (said on stderr) if it hung.

    A zenoh session's close waits for its links, and once hung for minutes on a loaded machine after
    SIGTERM; a stopping process must not. What `close` raised within the time is raised here. What
    hung is kept for `unclosed`: zenoh's exit hook waits for that session too, so the `instructionet`
    command then leaves without exit hooks (`cli.run`).
    """
    raised: list[BaseException] = []

    def _close() -> None:
        try:
            close()
        except BaseException as exc:  # handed to the caller below
            raised.append(exc)

    thread = threading.Thread(target=_close, name=f"close-{what}", daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        print(f"warning: {what} did not close within {seconds:g} s; exiting without it", file=sys.stderr)
        _unclosed.append(what)
        return False
    if raised:
        raise raised[0]
    return True
