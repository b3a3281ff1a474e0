"""ZenohBus: the Bus protocol on a zenoh 1.10 session, configured in code with explicit endpoints."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from common.errors import InstructioNetError
from common.wire.bus import ENCODING, Handle, LivelinessCallback, QueryHandler, SampleCallback

log = logging.getLogger(__name__)

MODES = ("peer", "client", "router")


def zenoh_config(
    *,
    mode: str = "client",
    connect: Sequence[str] = (),
    listen: Sequence[str] = (),
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A zenoh config that reaches exactly the given endpoints: no multicast scouting, no gossip.

    Without a file, both endpoint lists are always written, so zenoh's defaults (a peer listens on
    every interface) never apply: a session listens only where `listen` says and connects only where
    `connect` says. A file (TLS, mutual TLS, access control; deploy/README.md) is used as it is, with
    `mode` set and the endpoints given here replacing its own; scouting and gossip stay off unless the
    file mentions them, so a session never announces itself on a network nobody asked it to.

    Shared memory is on unless the file mentions it (zenoh 1.10's default, made explicit because the
    bus's cost depends on it): between processes of one host, a payload above 3 KB travels as a
    handle to a memory pool, not through the socket. `bench.bus` with it off: 2-3x the overhead over
    the in-process bus, and twice the router's CPU per MB (docs/services.md). The price: a router
    maps the pool of every client on its host that sent it one, and keeps it after that client exits
    (eclipse-zenoh/zenoh#2787); `{transport: {shared_memory: {enabled: false}}}` in a config file
    turns it off.

    Args:
        mode: "client" (through a router), "peer" or "router".
        connect: endpoints to connect to, e.g. ["tcp/127.0.0.1:7447"].
        listen: endpoints to listen on (a router's, or a peer's).
        config_file: a zenoh JSON5 config file.

    Raises:
        ValueError: an unknown mode, a client with nothing to connect to, or an unusable file.
    """
    if mode not in MODES:
        raise ValueError(f"zenoh mode must be one of {', '.join(MODES)}, got {mode!r}")
    text = ""
    if config_file is None:
        config = zenoh.Config()
    else:
        try:
            text = Path(config_file).read_text(encoding="utf-8")
            config = zenoh.Config.from_file(str(config_file))
        except Exception as exc:  # OSError, or the binding's ZError/ValueError for invalid files
            raise ValueError(f"{config_file}: not a usable zenoh config ({exc})") from None
    if mode == "client" and not connect and "connect" not in text:
        raise ValueError("a zenoh client needs at least one endpoint to connect to")
    config.insert_json5("mode", json.dumps(mode))
    if connect or config_file is None:
        config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    if listen or config_file is None:
        config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if "multicast" not in text:
        config.insert_json5("scouting/multicast/enabled", "false")
    if "gossip" not in text:
        config.insert_json5("scouting/gossip/enabled", "false")
    if "shared_memory" not in text:
        config.insert_json5("transport/shared_memory/enabled", "true")
    return config


class _Declared:
    """A zenoh declaration as a Handle: undeclared once, quietly when the session went first."""

    def __init__(self, target: Any, forget: Callable[[_Declared], None]) -> None:
        self._target: Any = target
        self._forget = forget

    def close(self) -> None:
        target, self._target = self._target, None
        if target is None:
            return
        self._forget(self)
        try:
            target.undeclare()
        except zenoh.ZError as exc:  # the session is already closed: the declaration is gone with it
            log.debug("undeclare after close: %s", exc)


def _guarded(what: str, call: Callable[..., None]) -> Callable[..., None]:
    def run(*args: Any) -> None:
        try:
            call(*args)
        except Exception:  # a receiver's bug must not reach zenoh's threads
            log.exception("%s raised", what)

    return run


class ZenohBus:
    """One zenoh session as a Bus (see common.wire.bus for the shared semantics).

    Reliable publications use Reliability.RELIABLE and CongestionControl.BLOCK; the others
    BEST_EFFORT and DROP. Publishers are declared once per (key, reliable) and reused.
    """

    def __init__(
        self,
        *,
        mode: str = "client",
        connect: Sequence[str] = (),
        listen: Sequence[str] = (),
        config_file: str | Path | None = None,
    ) -> None:
        self._session = zenoh.open(
            zenoh_config(mode=mode, connect=connect, listen=listen, config_file=config_file)
        )
        self._lock = threading.Lock()
        self._publishers: dict[tuple[str, bool], zenoh.Publisher] = {}
        self._handles: list[_Declared] = []
        self._closed = False

    def _keep(self, target: Any) -> Handle:
        handle = _Declared(target, self._forget)
        with self._lock:
            self._handles.append(handle)
        return handle

    def _forget(self, handle: _Declared) -> None:
        with self._lock:
            if handle in self._handles:
                self._handles.remove(handle)

    def _open(self) -> None:
        if self._closed:
            raise RuntimeError("the bus session is closed")

    def _publisher(self, key: str, reliable: bool) -> zenoh.Publisher:
        with self._lock:
            found = self._publishers.get((key, reliable))
            if found is None:
                found = self._session.declare_publisher(
                    key,
                    encoding=ENCODING,
                    congestion_control=(
                        zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP
                    ),
                    reliability=zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT,
                )
                self._publishers[(key, reliable)] = found
            return found

    def publish(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        """See Bus.publish."""
        self._open()
        self._publisher(key, reliable).put(payload)

    def matched(self, key: str) -> bool:
        """See Bus.matched."""
        self._open()
        status: Any = self._publisher(key, True).matching_status  # the stub says bool; it is MatchingStatus
        return bool(status.matching)

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        """See Bus.subscribe."""
        self._open()
        deliver = _guarded(f"subscriber of {key_expr}", callback)
        return self._keep(
            self._session.declare_subscriber(
                key_expr, lambda sample: deliver(str(sample.key_expr), sample.payload.to_bytes())
            )
        )

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Handle:
        """See Bus.declare_queryable."""
        self._open()

        def answer(query: zenoh.Query) -> None:
            payload = b"" if query.payload is None else query.payload.to_bytes()
            try:
                reply = handler(payload)
            except InstructioNetError as exc:  # an expected refusal (bad request, not ready): one line
                log.info("queryable of %s refused a query: %s", key_expr, exc)
                query.reply_err(f"{type(exc).__name__}: {exc}")
                return
            except Exception as exc:
                log.exception("queryable of %s raised", key_expr)
                query.reply_err(f"{type(exc).__name__}: {exc}")
                return
            query.reply(query.key_expr, reply, encoding=ENCODING)

        return self._keep(
            self._session.declare_queryable(key_expr, _guarded(f"queryable {key_expr}", answer))
        )

    def query(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> list[bytes]:
        """See Bus.query (zenoh's default target: the best matching queryable answers)."""
        self._open()
        replies = []
        for reply in self._session.get(key, payload=payload, encoding=ENCODING, timeout=timeout):
            if reply.ok is not None:
                replies.append(reply.ok.payload.to_bytes())
            elif reply.err is not None:
                log.warning(
                    "a queryable of %s answered with an error: %s", key, reply.err.payload.to_string()
                )
        return replies

    def declare_token(self, key: str) -> Handle:
        """See Bus.declare_token."""
        self._open()
        return self._keep(self._session.liveliness().declare_token(key))

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        """See Bus.subscribe_liveliness (history=True: tokens already present are reported)."""
        self._open()
        report = _guarded(f"liveliness subscriber of {key_expr}", callback)
        return self._keep(
            self._session.liveliness().declare_subscriber(
                key_expr,
                lambda sample: report(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT),
                history=True,
            )
        )

    def close(self) -> None:
        """See Bus.close."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            handles, self._handles = self._handles, []
            publishers, self._publishers = list(self._publishers.values()), {}
        for handle in reversed(handles):
            handle.close()
        for publisher in publishers:
            try:
                publisher.undeclare()
            except (RuntimeError, zenoh.ZError) as exc:  # a callback is publishing on it right now
                log.debug("publisher undeclare at close: %s (the session's close takes it)", exc)
        self._session.close()

    def __enter__(self) -> ZenohBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
