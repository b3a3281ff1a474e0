"""Prometheus metrics of the services: `inet_` prefix, base units, `_total` counters, bounded labels."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, start_http_server


class ReplayMetrics:
    """What the replay service exports; each service gets its own registry (no global state in tests).

    Labels are bounded: `reason` takes the codec's rejection reasons plus "rate_limited", `result`
    "stored" or "duplicate", and `side` "insert" or "sample".
    """

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry()
        r = self.registry
        self.inserts = Counter("inet_replay_inserts", "Transitions stored", registry=r)
        self.batches = Counter("inet_replay_batches", "Transition batches received", ["result"], registry=r)
        self.rejected = Counter("inet_replay_rejected", "Messages refused, by reason", ["reason"], registry=r)
        self.samples = Counter("inet_replay_samples", "Transitions served to the learner", registry=r)
        self.received_bytes = Counter(
            "inet_bus_received_bytes", "Payload bytes received", ["topic"], registry=r
        )
        self.blocked = Counter(
            "inet_replay_blocked_seconds", "Time spent waiting in the rate limiter", ["side"], registry=r
        )
        self.size = Gauge("inet_replay_size", "Transitions held", registry=r)
        self.samples_per_insert = Gauge(
            "inet_replay_samples_per_insert", "Transitions served per transition stored", registry=r
        )


def serve(registry: CollectorRegistry, port: int, addr: str = "127.0.0.1") -> None:
    """Serve `registry` on http://addr:port/metrics from a daemon thread (port 0: not at all)."""
    if port:
        start_http_server(port, addr=addr, registry=registry)
