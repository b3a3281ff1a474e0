"""The learner service on a bus: weights published and served, bad replies of every kind counted, no hang."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from prometheus_client import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from common.policy.weights import WEIGHTS_MAX_BYTES, to_model
from common.train.config import train_preset
from common.train.learner import LearnerCore
from common.train.probe import HeldOutProbe
from common.wire import topics
from common.wire.codec import DEFAULT_MAX_BYTES, decode, encode
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.messages import SampleBatch, SampleRequest, Weights, WeightsAnnouncement
from services.learner.config import LOG
from services.learner.service import LearnerService
from tests.fakes import FakeRenderer
from tests.helpers import bad_payloads

RUN = "test"
Sampler = Callable[..., SampleBatch]


def _wait(condition: Callable[[], bool], seconds: float = 30.0) -> bool:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


def _metrics(service: LearnerService) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    text = generate_latest(service.metrics.registry).decode()
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }


class FakeReplay:
    """A replay's sample queryable that answers with the next of `replies`, then with good batches.

    `shard`: the shard's key it answers on (None: the unsharded key); `inserted`: the inserted_total
    its good batches report (None: the sampler's).
    """

    def __init__(
        self,
        network: InProcessNetwork,
        sample: Sampler,
        replies: list[bytes] | None = None,
        shard: int | None = None,
        inserted: int | None = None,
    ):
        self.bus = InProcessBus(network)
        self.sample = sample
        self.replies = list(replies or [])
        self.requests: list[SampleRequest] = []
        self.inserted = inserted
        self.bus.declare_queryable(topics.sample(RUN, shard), self._answer)

    def _answer(self, payload: bytes) -> bytes:
        request = decode(payload, SampleRequest)
        self.requests.append(request)
        if self.replies:
            return self.replies.pop(0)
        batch = self.sample(request.count)
        return encode(batch if self.inserted is None else replace(batch, inserted_total=self.inserted))


@pytest.fixture
def serving() -> Iterator[Callable[[LearnerService], threading.Event]]:
    """Runs a service's loop on a thread; stops and joins it at the end (it must stop promptly)."""
    running: list[tuple[threading.Thread, threading.Event]] = []

    def start(service: LearnerService) -> threading.Event:
        stop = threading.Event()
        thread = threading.Thread(target=service.serve, args=(stop,), daemon=True)
        thread.start()
        running.append((thread, stop))
        return stop

    yield start
    for thread, stop in running:
        stop.set()
        thread.join(timeout=10)
        assert not thread.is_alive(), "the learner loop did not stop"


def test_weights_are_published_every_k_steps_and_served_to_late_joiners(
    tmp_path: Path, sample: Sampler, serving: Callable[[LearnerService], threading.Event]
) -> None:
    network = InProcessNetwork()
    replay = FakeReplay(network, sample)
    observer = InProcessBus(network)
    announced: list[WeightsAnnouncement] = []
    weights: list[bytes] = []
    on_announce = lambda k, p: announced.append(decode(p, WeightsAnnouncement))  # noqa: E731
    observer.subscribe(topics.weights_announce(RUN), on_announce)
    observer.subscribe(topics.weights(RUN), lambda k, p: weights.append(p))
    core = LearnerCore(
        train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu", publish_every=2, checkpoint_every=3
    )
    service = LearnerService(InProcessBus(network), RUN, core, name="l1", batch_size=3)
    token = observer.declare_token(topics.liveliness(RUN, "actor", "a1-0123abcd"))
    fakes = [observer.declare_token(topics.liveliness(RUN, "actor", name)) for name in ("a1", "x-12345678z")]
    assert _wait(lambda: service.actors_alive == 1 and service.rejected["bad_liveliness"] == 2)
    stop = serving(service)
    assert _wait(lambda: len(announced) >= 3)
    stop.set()
    assert [a.policy_version for a in announced[:3]] == [0, 1, 2]
    assert {a.learner_run_id for a in announced} == {core.learner_run_id}
    assert {r.count for r in replay.requests} == {3}
    assert {r.learner_run_id for r in replay.requests} == {core.learner_run_id}
    third = decode(weights[2], Weights, max_bytes=WEIGHTS_MAX_BYTES)
    assert third.policy_version == 2 and announced[2].nbytes == len(weights[2])
    (latest,) = observer.query(topics.weights_latest(RUN), b"any payload", timeout=5)
    newest = decode(latest, Weights, max_bytes=WEIGHTS_MAX_BYTES)
    assert newest.policy_version == core.policy_version >= 2
    to_model(newest)  # a late joiner builds the model from the answer alone
    assert (tmp_path / "checkpoint.pt").exists()  # checkpoint_every 3 passed
    token.close()
    for fake in fakes:
        fake.close()
    assert _wait(lambda: service.actors_alive == 0)
    metrics = _metrics(service)
    assert metrics[("inet_learner_train_steps_total", ())] == core.train_steps >= 4
    assert metrics[("inet_learner_samples_total", ())] == core.samples == 3 * core.train_steps
    assert metrics[("inet_learner_weights_published_total", ())] == service.published >= 3
    assert metrics[("inet_learner_policy_version", ())] == core.policy_version
    assert metrics[("inet_learner_loss", (("head", "total"),))] > 0
    assert ("inet_learner_loss", (("head", "click"),)) in metrics
    assert metrics[("inet_actors_alive", ())] == 0
    service.close()
    observer.close()
    replay.bus.close()


def test_bad_replies_are_counted_and_the_loop_goes_on(
    tmp_path: Path, sample: Sampler, serving: Callable[[LearnerService], threading.Event]
) -> None:
    network = InProcessNetwork()
    good = sample(2)
    unlabelled = replace(good, transitions=tuple(replace(t, shape=10_000) for t in good.transitions))
    garbage = [*bad_payloads(encode(good), DEFAULT_MAX_BYTES).values(), encode(unlabelled)]
    replay = FakeReplay(network, sample, garbage)
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu")
    service = LearnerService(InProcessBus(network), RUN, core, batch_size=2, backoff=0.01, max_backoff=0.02)
    serving(service)
    assert _wait(lambda: core.train_steps >= 1)
    expected = {"not_msgpack": 2, "bad_version": 1, "wrong_type": 1, "too_large": 1, "bad_field": 1}
    assert dict(service.rejected) == expected
    metrics = _metrics(service)
    for reason, count in expected.items():
        assert metrics[("inet_learner_rejected_total", (("reason", reason),))] == count
    assert len(replay.requests) >= len(garbage) + 1
    service.close()
    replay.bus.close()


def test_without_a_replay_the_loop_backs_off_and_stops_promptly(tmp_path: Path) -> None:
    network = InProcessNetwork()
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu")
    service = LearnerService(
        InProcessBus(network), RUN, core, query_timeout=0.1, backoff=0.05, max_backoff=0.2
    )
    stop = threading.Event()
    thread = threading.Thread(target=service.serve, args=(stop,), daemon=True)
    thread.start()
    time.sleep(1.0)
    assert 3 <= service.idle_rounds <= 12  # backing off (0.05, 0.1, 0.2, 0.2, ...), not spinning
    assert service.blocked_seconds > 0.5 and core.train_steps == 0
    assert "no sample batch came back" in service.why
    stop.set()
    thread.join(timeout=1.0)
    assert not thread.is_alive()
    observer = InProcessBus(network)
    (latest,) = observer.query(topics.weights_latest(RUN), b"", timeout=5)
    assert decode(latest, Weights, max_bytes=WEIGHTS_MAX_BYTES).policy_version == 0
    service.close()
    observer.close()


def test_each_publication_measures_the_held_out_probe(
    tmp_path: Path, sample: Sampler, serving: Callable[[LearnerService], threading.Event]
) -> None:
    network = InProcessNetwork()
    replay = FakeReplay(network, sample)
    config = train_preset("rc2-cpu")
    core = LearnerCore(config, tmp_path, preset="rc2-cpu", device="cpu", publish_every=1)
    probe = HeldOutProbe(config, 12, FakeRenderer)
    service = LearnerService(InProcessBus(network), RUN, core, batch_size=2, probe=probe)
    initial = dict(service.heldout)  # the initial publication measures the untrained weights
    assert 0.0 <= initial["heldout/accuracy/mode"] <= 1.0
    serving(service)
    assert _wait(lambda: core.train_steps >= 2)
    metrics = _metrics(service)
    mode = metrics[("inet_learner_heldout_accuracy", (("head", "mode"),))]
    assert 0.0 <= mode <= 1.0 and ("inet_learner_heldout_accuracy", (("head", "color"),)) in metrics
    service.close()
    replay.bus.close()


def test_actor_tokens_are_counted_up_to_a_bound(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("services.learner.service.MAX_ACTORS", 2)
    network = InProcessNetwork()
    observer = InProcessBus(network)
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu")
    service = LearnerService(InProcessBus(network), RUN, core, name="l1", batch_size=3)
    tokens = [observer.declare_token(topics.liveliness(RUN, "actor", f"a{i}-0123abcd")) for i in range(3)]
    assert _wait(lambda: service.actors_alive == 2 and service.rejected["bad_liveliness"] == 1)
    for token in tokens:
        token.close()
    assert _wait(lambda: service.actors_alive == 0)
    service.close()
    observer.close()


def test_a_sharded_run_trains_on_every_shards_share(
    tmp_path: Path, sample: Sampler, serving: Callable[[LearnerService], threading.Event]
) -> None:
    network = InProcessNetwork()
    shards = [FakeReplay(network, sample, shard=k, inserted=100 * (k + 1)) for k in range(2)]
    unsharded = FakeReplay(network, sample)  # a replay of the unsharded key is not asked
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu", publish_every=2)
    service = LearnerService(InProcessBus(network), RUN, core, batch_size=5, replay_shards=2)
    serving(service)
    assert _wait(lambda: core.train_steps >= 4)
    service.close()
    assert core.samples == 5 * core.train_steps  # every step the whole batch, from both shards
    assert not unsharded.requests
    for replay in shards:  # 3 and 2 by turns, so neither shard is drawn from more
        counts = [r.count for r in replay.requests[:4]]
        assert sorted(counts) == [2, 2, 3, 3] and counts[0] != counts[1]
    logged = [json.loads(line) for line in (tmp_path / LOG).read_text().splitlines()]
    assert logged[-1]["frames"] == 100 + 200  # the run's frames: both shards' totals


def test_a_shard_that_is_away_costs_its_share_of_the_data_not_the_pace(
    tmp_path: Path, sample: Sampler, serving: Callable[[LearnerService], threading.Event]
) -> None:
    network = InProcessNetwork()
    up = FakeReplay(network, sample, shard=0)  # shard 1 never started
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu")
    service = LearnerService(
        InProcessBus(network), RUN, core, batch_size=4, query_timeout=3.0, backoff=0.2, replay_shards=2
    )
    serving(service)
    start = time.monotonic()
    assert _wait(lambda: core.train_steps >= 12)
    took = time.monotonic() - start
    service.close()
    # Asked every round, the absent shard would hold each for the 3 s query timeout: 36 s. It rests
    # instead (0.2, 0.4, 0.8 s, ...), and on trial holds a round for the 0.25 s grace only.
    assert took < 3.0 * 12 / 2, took
    assert up.requests[0].count == 2 and {r.count for r in up.requests[1:]} <= {2, 4}
    assert 4 in {r.count for r in up.requests}  # while shard 1 rests, shard 0 gives the whole batch


def test_with_no_shard_answering_the_loop_says_which_did_not(tmp_path: Path) -> None:
    network = InProcessNetwork()
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, preset="rc2-cpu", device="cpu")
    service = LearnerService(InProcessBus(network), RUN, core, query_timeout=0.1, replay_shards=3)
    assert not service.round()
    assert service.why.startswith("shard 0: no sample batch came back") and "shard 2: " in service.why
    service.close()
    with pytest.raises(ValueError, match="replay shards must be an int in 1..64"):
        LearnerService(InProcessBus(network), RUN, core, replay_shards=0)
