"""Live progress of a run: the services' /metrics scraped and folded into one terminal line."""

from __future__ import annotations

import http.client
import urllib.error
import urllib.request
from collections.abc import Mapping
from dataclasses import dataclass

from prometheus_client.parser import text_string_to_metric_families

Samples = dict[str, list[tuple[dict[str, str], float]]]
"""Sample name -> (labels, value) of one scrape."""


def scrape(url: str, timeout: float = 1.0) -> Samples:
    """The samples at `url`; empty when the service is not (yet) answering."""
    try:
        with urllib.request.urlopen(url, timeout=timeout) as response:
            text = response.read().decode("utf-8")
    except (urllib.error.URLError, OSError, ValueError, http.client.HTTPException):
        # HTTPException too: a connect to a loopback port nothing listens on yet can meet itself (TCP
        # self-connect in the ephemeral range) and read its own request back as a "status line".
        return {}
    found: Samples = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            found.setdefault(sample.name, []).append((dict(sample.labels), float(sample.value)))
    return found


def total(samples: Samples, name: str, **labels: str) -> float | None:
    """The sum of `name` over the samples whose labels include `labels`; None when there are none."""
    values = [v for have, v in samples.get(name, []) if all(have.get(k) == x for k, x in labels.items())]
    return sum(values) if values else None


def _summed(scrapes: list[Samples], name: str) -> float | None:
    """`total` over several services (the replay's shards); None when none reports it."""
    values = [found for found in (total(s, name) for s in scrapes) if found is not None]
    return sum(values) if values else None


@dataclass
class Progress:
    """Folds successive scrapes of every service into rates and one line."""

    last: dict[str, float] | None = None
    last_time: float = 0.0

    def figures(self, scrapes: Mapping[str, Samples]) -> dict[str, float]:
        """The run's headline figures from one scrape of each service (name -> samples)."""
        actors = [s for name, s in scrapes.items() if name.startswith("actor")]
        replays = [s for name, s in scrapes.items() if name.startswith("replay")]  # one, or its shards
        learner, evaluator = (scrapes.get(n, {}) for n in ("learner", "evaluator"))
        found: dict[str, float | None] = {
            "env_steps": sum(total(s, "inet_actor_env_steps_total") or 0.0 for s in actors),
            "replay_size": _summed(replays, "inet_replay_size"),
            "inserted": _summed(replays, "inet_replay_inserts_total"),
            "train_steps": total(learner, "inet_learner_train_steps_total"),
            "samples": total(learner, "inet_learner_samples_total"),
            "policy_version": total(learner, "inet_learner_policy_version"),
            "loss": total(learner, "inet_learner_loss", head="total"),
            "heldout_mode": total(learner, "inet_learner_heldout_accuracy", head="mode"),
            "heldout_color": total(learner, "inet_learner_heldout_accuracy", head="color"),
            "actors_alive": total(learner, "inet_actors_alive"),
            "evaluated_version": total(evaluator, "inet_evaluator_policy_version"),
            "eval_f1b": total(evaluator, "inet_evaluator_score", metric="f1b"),
            "eval_f1a": total(evaluator, "inet_evaluator_score", metric="f1a"),
        }
        return {k: v for k, v in found.items() if v is not None}

    def line(self, figures: dict[str, float], now: float) -> str:
        """One status line; rates from the previous call's figures."""
        rates = {}
        if self.last is not None and now > self.last_time:
            for name in ("env_steps", "samples"):
                if name in figures and name in self.last:
                    rates[name] = (figures[name] - self.last[name]) / (now - self.last_time)
        self.last, self.last_time = dict(figures), now

        def get(name: str, fmt: str = "{:.0f}") -> str:
            return fmt.format(figures[name]) if name in figures else "-"

        parts = [
            f"env steps {get('env_steps')}"
            + (f" ({rates['env_steps']:.0f}/s)" if "env_steps" in rates else ""),
            f"replay {get('replay_size')} held / {get('inserted')} in",
            f"train steps {get('train_steps')}"
            + (f" ({rates['samples']:.0f} samples/s)" if "samples" in rates else ""),
            f"policy v{get('policy_version')}",
            f"loss {get('loss', '{:.3f}')}",
            f"held-out acc mode {get('heldout_mode', '{:.2f}')} colour {get('heldout_color', '{:.2f}')}",
            f"actors alive {get('actors_alive')}",
        ]
        if "evaluated_version" in figures:
            parts.append(
                f"eval v{get('evaluated_version')}: "
                f"F1b {get('eval_f1b', '{:.3f}')} F1a {get('eval_f1a', '{:.3f}')}"
            )
        return " | ".join(parts)
