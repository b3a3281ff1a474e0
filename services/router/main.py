"""`instructionet router`: run a zenoh router until interrupted (Ctrl-C or SIGTERM)."""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path

import zenoh

from common.wire.zenoh_bus import zenoh_config
from services.router.config import DEFAULT_LISTEN, RouterConfig, RouterError
from services.signals import close_within, stop_on_signals

__all__ = ["DEFAULT_LISTEN", "RouterConfig", "RouterError", "router_config", "run"]


def router_config(listen: Sequence[str], config_file: Path | None = None) -> zenoh.Config:
    """The router's config: listen-only, or a user's zenoh config file (TLS, access control).

    A file is used as it is (`zenoh_config`): --listen replaces its endpoints when given, and
    multicast scouting stays off unless the file turns it on.
    """
    try:
        return zenoh_config(mode="router", listen=list(listen), config_file=config_file)
    except ValueError as exc:
        raise RouterError(str(exc)) from None


def run(config: RouterConfig, ready: threading.Event | None = None) -> None:
    """Open the router, say where it listens, and serve until SIGINT or SIGTERM.

    The process's main: if its session does not close within `signals.CLOSE_SECONDS`, `cli.run` ends
    the process without exit hooks (exit status 0), since zenoh's exit hook would wait for that session.
    """
    listen = config.endpoints
    try:
        session = zenoh.open(router_config(listen, config.config_file))
    except zenoh.ZError as exc:
        raise RouterError(
            f"cannot start the router on {', '.join(listen) or 'the configured endpoints'}: {exc}"
        ) from None
    stop, restore_signals = stop_on_signals()
    try:
        print(
            f"router {session.info.zid()} listening on {', '.join(listen) or 'the configured endpoints'}",
            flush=True,
        )
        if ready is not None:
            ready.set()
        # Polled, not one wait without a timeout: a signal that the kernel hands to one of zenoh's
        # threads does not wake a main thread blocked in a lock, and Python runs handlers only there.
        while not stop.wait(0.5):
            pass
    finally:
        restore_signals()
        close_within(session.close, "the router's session")  # if it hangs, `cli.run` exits without it
        print("router stopped", flush=True)
