"""MeteredBus: any Bus, counting payload bytes and messages per topic kind into Prometheus."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter

from common.wire import topics
from common.wire.bus import Bus, Handle, LivelinessCallback, QueryHandler, SampleCallback


class BusMetrics:
    """`inet_bus_{sent,received}_{bytes,messages}_total{topic}`; `topic` is the key's kind (bounded)."""

    def __init__(self, registry: CollectorRegistry) -> None:
        r = registry
        self.sent_bytes = Counter("inet_bus_sent_bytes", "Payload bytes sent", ["topic"], registry=r)
        self.sent_messages = Counter("inet_bus_sent_messages", "Messages sent", ["topic"], registry=r)
        self.received_bytes = Counter(
            "inet_bus_received_bytes", "Payload bytes received", ["topic"], registry=r
        )
        self.received_messages = Counter(
            "inet_bus_received_messages", "Messages received", ["topic"], registry=r
        )

    def sent(self, key: str, payload: bytes) -> None:
        """Count one message sent on `key`."""
        kind = topics.kind(key)
        self.sent_bytes.labels(kind).inc(len(payload))
        self.sent_messages.labels(kind).inc()

    def received(self, key: str, payload: bytes) -> None:
        """Count one message received on `key`."""
        kind = topics.kind(key)
        self.received_bytes.labels(kind).inc(len(payload))
        self.received_messages.labels(kind).inc()


class MeteredBus:
    """Wraps a Bus: publications and query payloads count as sent, deliveries and replies as received.

    Query replies count on the query's key; a queryable counts the request as received and its
    answer as sent. Liveliness carries no payload and is not counted.
    """

    def __init__(self, bus: Bus, registry: CollectorRegistry) -> None:
        self.inner = bus
        self.metrics = BusMetrics(registry)

    def publish(self, key: str, payload: bytes, *, reliable: bool = True) -> None:
        """See Bus.publish."""
        self.inner.publish(key, payload, reliable=reliable)
        self.metrics.sent(key, payload)

    def matched(self, key: str) -> bool:
        """See Bus.matched."""
        return self.inner.matched(key)

    def subscribe(self, key_expr: str, callback: SampleCallback) -> Handle:
        """See Bus.subscribe."""

        def counted(key: str, payload: bytes) -> None:
            self.metrics.received(key, payload)
            callback(key, payload)

        return self.inner.subscribe(key_expr, counted)

    def declare_queryable(self, key_expr: str, handler: QueryHandler) -> Handle:
        """See Bus.declare_queryable."""

        def counted(payload: bytes) -> bytes:
            self.metrics.received(key_expr, payload)
            reply = handler(payload)
            self.metrics.sent(key_expr, reply)
            return reply

        return self.inner.declare_queryable(key_expr, counted)

    def query(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> list[bytes]:
        """See Bus.query."""
        self.metrics.sent(key, payload)
        replies = self.inner.query(key, payload, timeout)
        for reply in replies:
            self.metrics.received(key, reply)
        return replies

    def declare_token(self, key: str) -> Handle:
        """See Bus.declare_token."""
        return self.inner.declare_token(key)

    def subscribe_liveliness(self, key_expr: str, callback: LivelinessCallback) -> Handle:
        """See Bus.subscribe_liveliness."""
        return self.inner.subscribe_liveliness(key_expr, callback)

    def close(self) -> None:
        """See Bus.close."""
        self.inner.close()
