"""The evaluator service on a bus: every V versions, newest wins, late join, bad messages counted."""

from __future__ import annotations

import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import pytest
from prometheus_client import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from common.errors import WireError
from common.train.config import train_preset
from common.wire import topics
from common.wire.codec import decode, encode
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.messages import EvalReport, Weights
from services.evaluator.core import EvaluatorCore
from services.evaluator.service import EvaluatorService
from tests.fakes import FakeRenderer
from tests.helpers import bad_payloads

RUN = "test"


class GatedCore:
    """Evaluates instantly, but only when the test lets it: each call waits for one `release()`."""

    def __init__(self, last_version: int | None = None, fail: tuple[int, ...] = ()) -> None:
        self.last_version = last_version
        self.fail = fail
        self.started: list[int] = []
        self._gate = threading.Semaphore(0)

    def release(self, count: int = 1) -> None:
        for _ in range(count):
            self._gate.release()

    def evaluate(self, weights: Weights, stop: Callable[[], bool] | None = None) -> EvalReport:
        self.started.append(weights.policy_version)
        self._gate.acquire()
        if weights.policy_version in self.fail:
            raise RuntimeError("the renderer fell over")
        return EvalReport(weights.learner_run_id, weights.policy_version, "rc-2/test", 1, 0.5, 0.25, 0.0, 3.0)


def _wait(condition: Callable[[], bool], seconds: float = 10.0) -> bool:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


class Learner:
    """The learner's side of the bus in these tests: publishes weights, hears reports."""

    def __init__(self, network: InProcessNetwork) -> None:
        self.bus = InProcessBus(network)
        self.reports: list[EvalReport] = []
        self.bus.subscribe(
            topics.eval_reports(RUN), lambda key, data: self.reports.append(decode(data, EvalReport))
        )

    def publish(self, *payloads: bytes) -> None:
        for payload in payloads:
            self.bus.publish(topics.weights(RUN), payload)


def _reason(payload: bytes, max_bytes: int) -> str:
    """Why the codec refuses `payload` as Weights."""
    with pytest.raises(WireError) as caught:
        decode(payload, Weights, max_bytes=max_bytes)
    return caught.value.reason


def _small(weights: Weights) -> Weights:
    """Weights without tensors: enough for a gated core, and quick to send."""
    return replace(weights, tensors={})


def test_every_v_versions_the_newest_is_evaluated(weights_of: Callable[[int], Weights]) -> None:
    network = InProcessNetwork()
    learner = Learner(network)
    core = GatedCore()
    service = EvaluatorService(InProcessBus(network), RUN, core, every=3, weights_timeout=0.1)
    learner.publish(encode(_small(weights_of(0))))
    assert _wait(lambda: core.started == [0])  # the first version it gets
    learner.publish(*(encode(_small(weights_of(v))) for v in (1, 2, 4, 5, 3)))
    assert _wait(lambda: service.pending == 5)  # arrived while v0 was evaluated: the newest waits
    core.release()
    assert _wait(lambda: core.started == [0, 5])
    core.release()
    assert _wait(lambda: service.last_version == 5)
    learner.publish(*(encode(_small(weights_of(v))) for v in (4, 6, 7)))  # older, then not yet due (< 8)
    assert _wait(lambda: service.pending == 7)
    learner.publish(encode(_small(weights_of(8))))
    assert _wait(lambda: core.started == [0, 5, 8])
    core.release()
    assert _wait(lambda: [r.policy_version for r in learner.reports] == [0, 5, 8])
    assert service.evaluations == 3 and service.pending is None
    service.close()
    learner.bus.close()


def test_a_learner_started_afresh_is_warned_about_once_and_stale_versions_are_quiet(
    weights_of: Callable[[int], Weights], caplog: pytest.LogCaptureFixture
) -> None:
    network = InProcessNetwork()
    learner = Learner(network)
    core = GatedCore()
    core.release(3)
    service = EvaluatorService(InProcessBus(network), RUN, core, weights_timeout=0.1)
    learner.publish(encode(_small(weights_of(5))))
    assert _wait(lambda: service.last_version == 5)
    with caplog.at_level("WARNING", logger="services.evaluator.service"):
        learner.publish(encode(_small(weights_of(4))))  # a late copy from the same learner: old news
        afresh = [replace(_small(weights_of(v)), learner_run_id="learner-new") for v in (0, 1, 6)]
        learner.publish(*(encode(w) for w in afresh))
        assert _wait(lambda: core.started == [5, 6])  # it is evaluated again once it passes 5
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "policy version 0 of learner-new" in warnings[0], warnings
    assert "start afresh" in warnings[0]
    service.close()
    learner.bus.close()


def test_a_late_joiner_asks_for_the_latest_and_a_restart_continues_after_its_last_row(
    weights_of: Callable[[int], Weights],
) -> None:
    network = InProcessNetwork()
    learner = Learner(network)
    learner.bus.declare_queryable(topics.weights_latest(RUN), lambda _: encode(_small(weights_of(12))))
    alive: list[str] = []
    learner.bus.subscribe_liveliness(
        topics.liveliness_all(RUN, "evaluator"), lambda key, up: alive.append(key)
    )
    core = GatedCore(last_version=10)  # results.csv ends with version 10
    service = EvaluatorService(InProcessBus(network), RUN, core, every=2, name="ev1")
    assert _wait(lambda: core.started == [12])  # asked at start: no publication needed
    core.release()
    assert _wait(lambda: len(learner.reports) == 1) and learner.reports[0].policy_version == 12
    assert _wait(lambda: alive == [topics.liveliness(RUN, "evaluator", "ev1")])
    service.close()

    core = GatedCore(last_version=12)
    again = EvaluatorService(InProcessBus(network), RUN, core, every=2)
    learner.publish(encode(_small(weights_of(13))))
    assert _wait(lambda: again.pending == 13)
    assert core.started == []  # 12 was evaluated, and 13 is less than 12 + 2
    again.close()
    learner.bus.close()


def test_a_failing_evaluation_is_counted_and_the_next_version_evaluated(
    weights_of: Callable[[int], Weights],
) -> None:
    network = InProcessNetwork()
    learner = Learner(network)
    core = GatedCore(fail=(1,))
    service = EvaluatorService(InProcessBus(network), RUN, core, weights_timeout=0.1)
    core.release(2)
    learner.publish(encode(_small(weights_of(1))))
    assert _wait(lambda: service.failures == 1)
    learner.publish(encode(_small(weights_of(2))))
    assert _wait(lambda: [r.policy_version for r in learner.reports] == [2])
    assert service.last_version == 2
    service.close()
    learner.bus.close()


def test_bad_messages_are_counted_by_reason_and_the_service_still_evaluates(
    tmp_path: Path, weights_of: Callable[[int], Weights]
) -> None:
    network = InProcessNetwork()
    learner = Learner(network)
    learner.bus.declare_queryable(topics.weights_latest(RUN), lambda _: b"\xc1not weights")
    config = train_preset("rc2-cpu", env={"max_steps": 4})
    core = EvaluatorCore(config, tmp_path, episodes=1, renderer=FakeRenderer())
    valid = encode(weights_of(7))
    service = EvaluatorService(InProcessBus(network), RUN, core, max_bytes=len(valid) + 16)
    assert _wait(lambda: service.rejected["not_msgpack"] == 1)  # the late-join reply
    bad = bad_payloads(valid, max_bytes=len(valid) + 16)
    unbuildable = encode(replace(weights_of(6), config='{"width": "wide"}'))
    learner.publish(*bad.values(), unbuildable)
    # the worker must try version 6 before 7 arrives: a newer version waiting would supersede it
    assert _wait(lambda: service.rejected["bad_field"] == 1)
    learner.publish(valid)
    assert _wait(lambda: len(learner.reports) == 1)
    (report,) = learner.reports
    assert (report.policy_version, report.episodes, report.dataset) == (7, 1, "rc-2/test")
    expected = Counter(_reason(p, len(valid) + 16) for p in bad.values())
    assert {"not_msgpack", "too_large", "bad_version", "wrong_type"} <= set(expected)
    # plus the late-join reply, and the weights that build no model (refused by the worker)
    assert service.rejected == expected + Counter(not_msgpack=1, bad_field=1)
    families = {
        f.name: f for f in text_string_to_metric_families(generate_latest(service.metrics.registry).decode())
    }

    def value(family: str, suffix: str = "", **labels: str) -> float:
        return next(
            s.value
            for s in families[family].samples
            if s.name == family + suffix and all(s.labels.get(k) == v for k, v in labels.items())
        )

    assert value("inet_evaluator_evaluations", "_total") == 1
    assert value("inet_evaluator_episodes", "_total") == 1
    assert value("inet_evaluator_policy_version") == 7
    assert value("inet_evaluator_score", metric="aed") == report.aed
    assert value("inet_evaluator_score", metric="f1b") == report.f1b
    assert value("inet_evaluator_evaluation_seconds") > 0
    assert value("inet_evaluator_rejected", "_total", reason="too_large") == 1
    assert sum(
        s.value for s in families["inet_evaluator_rejected"].samples if s.name.endswith("_total")
    ) == sum(service.rejected.values())
    service.close()
    learner.bus.close()
