"""The evaluator service's Prometheus metrics (the bus's own come from common.wire.metered)."""

from __future__ import annotations

from prometheus_client import CollectorRegistry, Counter, Gauge

from common.train.evaluate import METRICS
from common.wire.codec import REASONS
from common.wire.messages import EvalReport


class EvaluatorMetrics:
    """What the evaluator exports, in its own registry.

    Labels are bounded: `metric` takes f1b, f1e, f1a and aed; `reason` the codec's rejection reasons.
    """

    def __init__(self, registry: CollectorRegistry | None = None) -> None:
        self.registry = registry or CollectorRegistry()
        r = self.registry
        self.evaluations = Counter("inet_evaluator_evaluations", "Policy versions evaluated", registry=r)
        self.failures = Counter(
            "inet_evaluator_failures", "Evaluations that raised (logged; the service goes on)", registry=r
        )
        self.episodes = Counter("inet_evaluator_episodes", "Test episodes run", registry=r)
        self.rejected = Counter(
            "inet_evaluator_rejected", "Messages refused, by reason", ["reason"], registry=r
        )
        for reason in REASONS:  # every reason exported from the start, at 0
            self.rejected.labels(reason)
        self.score = Gauge(
            "inet_evaluator_score", "The last evaluation's mean score (AED in edits)", ["metric"], registry=r
        )
        self.policy_version = Gauge(
            "inet_evaluator_policy_version", "The last policy version evaluated (-1: none)", registry=r
        )
        self.policy_version.set(-1)
        self.evaluation_seconds = Gauge(
            "inet_evaluator_evaluation_seconds", "Wall time of the last evaluation", registry=r
        )

    def evaluated(self, report: EvalReport, seconds: float) -> None:
        """Count one evaluation and show its scores."""
        self.evaluations.inc()
        self.episodes.inc(report.episodes)
        for name in METRICS:
            self.score.labels(name).set(getattr(report, name))
        self.policy_version.set(report.policy_version)
        self.evaluation_seconds.set(seconds)
