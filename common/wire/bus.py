"""The Bus protocol the services talk through: pub/sub, queries, liveliness; bytes in, bytes out.

Two implementations: `common.wire.zenoh_bus.ZenohBus` (the real one) and
`common.wire.inprocess.InProcessBus` (threads and queues, for tests). Both give the same behaviour:
callbacks run on a bus thread, never the caller's; one subscriber sees one publisher's messages in
order (while it keeps up: zenoh's shared memory does not keep this past a 100 ms stall of the
receiving thread, docs/wire.md "Delivery"); `reliable=True` blocks the publisher while a receiver is
behind (zenoh CongestionControl.BLOCK) and `reliable=False` drops instead (DROP, for telemetry); a
callback or handler that raises is logged and the bus keeps running. Key expressions come from
`common.wire.topics`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

SampleCallback = Callable[[str, bytes], None]
"""Called with (key, payload) for each message received."""

QueryHandler = Callable[[bytes], bytes]
"""Answers a query's payload with the reply's payload; raising answers with an error reply."""

LivelinessCallback = Callable[[str, bool], None]
"""Called with (token key, True) when a token appears and (token key, False) when it goes."""

ENCODING = "application/msgpack"
"""The encoding every payload is declared with (all of them are `common.wire.codec` messages)."""


class Handle(Protocol):
    """A declaration (subscriber, queryable, token); close() undeclares it, and a second close is a no-op."""

    def close(self) -> None:
        """Undeclare."""


class Bus(Protocol):
    """One session on the bus; close() undeclares everything it declared (its tokens vanish)."""

    def publish(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        """Send `payload` to the subscribers of `key`: reliable blocks when they lag, else may drop."""

    def matched(self, key: str) -> bool:
        """Whether a subscriber of `key` is known now (publish before that is lost)."""

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        """Call `callback` for every message published on a key that `key_expr` matches."""

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Handle:
        """Answer queries on `key_expr` with `handler`."""

    def query(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> list[bytes]:
        """The successful replies of the queryables of `key` that answered within `timeout` seconds.

        Error replies (a handler raised) are logged and left out; no answer gives [] after `timeout`.
        """

    def declare_token(self, key: str) -> Handle:
        """A liveliness token on `key`, present until closed or until this session closes."""

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        """Report the tokens that `key_expr` matches: those present now, then each change."""

    def close(self) -> None:
        """Undeclare everything and leave the bus; a second close is a no-op."""
