"""The actor's Prometheus metrics (the bus's own come from common.wire.metered)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram

EXPERT_BUCKETS = (0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0)
"""Seconds; the expert labels an RC-8 state in about 2 ms and an RC-V one in a few (bench.expert)."""


class ActorMetrics:
    """What an actor exports, in its own registry.

    Labels are bounded: `result` of batches is "sent", "resent" or "acked"; `reason` takes the codec's
    rejection reasons; `field` of dropped rows, the Transition fields `check_rows` names.
    """

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry()
        r = self.registry
        self.env_steps = Counter("inet_actor_env_steps", "Env steps taken", registry=r)
        self.episodes = Counter("inet_actor_episodes", "Episodes ended", registry=r)
        self.early_terminations = Counter(
            "inet_actor_early_terminations", "Episodes the expert ended as beyond recovery", registry=r
        )
        self.expert_seconds = Histogram(
            "inet_actor_expert_seconds",
            "Time the expert took to label a state",
            buckets=EXPERT_BUCKETS,
            registry=r,
        )
        self.batches = Counter(
            "inet_actor_batches", "Transition batches, by what happened", ["result"], registry=r
        )
        self.pending = Gauge(
            "inet_actor_pending_batches", "Batches sent and not yet acknowledged", registry=r
        )
        self.blocked = Counter(
            "inet_actor_blocked_seconds", "Time spent waiting for acknowledgements (outbox full)", registry=r
        )
        self.policy_version = Gauge("inet_actor_policy_version", "Version of the weights acting", registry=r)
        self.weights_loaded = Counter("inet_actor_weights_loaded", "Weight versions swapped in", registry=r)
        self.rejected = Counter("inet_actor_rejected", "Messages refused, by reason", ["reason"], registry=r)
        self.dropped_rows = Counter(
            "inet_actor_dropped_rows",
            "Rows left out of batches because the replay would refuse them, by Transition field",
            ["field"],
            registry=r,
        )
