"""The replay service's Prometheus metrics (the bus's own come from common.wire.metered)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge


class ReplayMetrics:
    """What the replay service exports; each service gets its own registry (no global state in tests).

    Labels are bounded: `reason` takes the codec's rejection reasons plus "rate_limited", "overloaded",
    "too_many", "conflict" and "bad_row", `result` "stored" or "duplicate", and `side` "insert" or
    "sample".
    """

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry()
        r = self.registry
        self.inserts = Counter("inet_replay_inserts", "Transitions stored", registry=r)
        self.batches = Counter("inet_replay_batches", "Transition batches received", ["result"], registry=r)
        self.rejected = Counter("inet_replay_rejected", "Messages refused, by reason", ["reason"], registry=r)
        self.samples = Counter("inet_replay_samples", "Transitions served to the learner", registry=r)
        self.blocked = Counter(
            "inet_replay_blocked_seconds", "Time spent waiting in the rate limiter", ["side"], registry=r
        )
        self.size = Gauge("inet_replay_size", "Transitions held", registry=r)
        self.quarantined = Gauge(
            "inet_replay_quarantined_records",
            "Journal records quarantined when the journal was opened",
            registry=r,
        )
        self.samples_per_insert = Gauge(
            "inet_replay_samples_per_insert", "Transitions served per transition stored", registry=r
        )
