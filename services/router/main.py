"""`instructionet router`: run a zenoh router until interrupted (Ctrl-C or SIGTERM)."""

from __future__ import annotations

import json
import signal
import threading
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

import zenoh

from common.errors import InstructioNetError
from common.wire.zenoh_bus import zenoh_config

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


class RouterError(InstructioNetError, RuntimeError):
    """A router that cannot start: a bad config file, or an endpoint it cannot listen on."""


def router_config(listen: Sequence[str], config_file: Path | None = None) -> zenoh.Config:
    """The router's config: a user's zenoh config file as given (TLS, access control), or listen-only.

    A file is used as it is, except that multicast scouting stays off unless the file turns it on,
    so a router never announces itself on a network nobody asked it to.
    """
    if config_file is None:
        return zenoh_config(mode="router", listen=list(listen))
    try:
        config = zenoh.Config.from_file(str(config_file))
    except Exception as exc:  # the binding raises ZError (or ValueError) for unreadable and invalid files
        raise RouterError(f"{config_file}: not a usable zenoh config ({exc})") from None
    config.insert_json5("mode", '"router"')
    if listen:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    # The binding cannot tell a default from a setting, so look at the file: scouting stays off
    # unless the file mentions multicast at all.
    if "multicast" not in config_file.read_text(encoding="utf-8"):
        config.insert_json5("scouting/multicast/enabled", "false")
    return config


def run(listen: Sequence[str], config_file: Path | None = None, ready: threading.Event | None = None) -> None:
    """Open the router, say where it listens, and serve until SIGINT or SIGTERM."""
    try:
        session = zenoh.open(router_config(listen, config_file))
    except zenoh.ZError as exc:
        raise RouterError(
            f"cannot start the router on {', '.join(listen) or 'the configured endpoints'}: {exc}"
        ) from None
    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    previous = {sig: signal.signal(sig, _stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        print(
            f"router {session.info.zid()} listening on {', '.join(listen) or 'the configured endpoints'}",
            flush=True,
        )
        if ready is not None:
            ready.set()
        stop.wait()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        session.close()
        print("router stopped", flush=True)
