"""The learner service's Prometheus metrics (the bus's own come from common.wire.metered)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge

from common.policy.network import HEADS

LOSS_HEADS = ("total", *HEADS)
"""Values of the `head` label of inet_learner_loss: the total, then each head Learner.step reports."""


class LearnerMetrics:
    """What the learner service exports; each service gets its own registry (no global state in tests).

    Labels are bounded: `head` takes LOSS_HEADS (HEADS for the held-out accuracy), `reason` the
    codec's rejection reasons.
    """

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry()
        r = self.registry
        self.train_steps = Counter("inet_learner_train_steps", "Gradient steps taken", registry=r)
        self.samples = Counter("inet_learner_samples", "Transitions trained on", registry=r)
        self.samples_per_second = Gauge(
            "inet_learner_samples_per_second", "Transitions trained on per second, lately", registry=r
        )
        self.loss = Gauge("inet_learner_loss", "Loss of the last step, per head", ["head"], registry=r)
        self.policy_version = Gauge("inet_learner_policy_version", "Newest version published", registry=r)
        self.weights_published = Counter(
            "inet_learner_weights_published", "Weight versions published", registry=r
        )
        self.blocked = Counter(
            "inet_learner_blocked_seconds", "Time spent waiting for sample batches", registry=r
        )
        self.rejected = Counter(
            "inet_learner_rejected", "Sample replies refused, by reason", ["reason"], registry=r
        )
        self.policy_lag = Gauge(
            "inet_learner_policy_lag_versions",
            "Versions between the newest published and those that acted in the last batch (mean)",
            registry=r,
        )
        self.heldout_accuracy = Gauge(
            "inet_learner_heldout_accuracy",
            "Accuracy per head on the held-out probe (expert states of test scenes), at the last publication",
            ["head"],
            registry=r,
        )
        self.actors_alive = Gauge("inet_actors_alive", "Actors whose liveliness token is present", registry=r)
