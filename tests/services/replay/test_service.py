"""The replay service on a bus: batches acked once, samples served, bad messages counted, service unharmed."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from prometheus_client import generate_latest
from prometheus_client.parser import text_string_to_metric_families

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.transitions import batch_from_steps
from common.wire import topics
from common.wire.codec import DEFAULT_MAX_BYTES, decode, encode
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.messages import Ack, SampleBatch, SampleRequest
from services.actor.outbox import Outbox
from services.replay.core import ReplayCore
from services.replay.limiter import SamplesPerInsert
from services.replay.service import ReplayService
from tests.fakes import FakeRenderer
from tests.helpers import SPOILS, bad_payloads, spoiled

RUN = "test"


@pytest.fixture(scope="module")
def steps() -> list[Step]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    found = [s for i in range(4) for s in run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)]
    env.close()
    return found


def _wait(condition: Callable[[], bool], seconds: float = 5.0) -> None:
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)


def test_batches_are_acked_once_and_samples_served_despite_garbage(tmp_path: Path, steps: list[Step]) -> None:
    network = InProcessNetwork()
    service = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 1000), sample_timeout=1)
    actor = InProcessBus(network)
    acks: list[Ack] = []
    lock = threading.Lock()

    def on_ack(key: str, payload: bytes) -> None:
        with lock:
            acks.append(decode(payload, Ack))

    actor.subscribe(topics.acks(RUN, "actor-a"), on_ack)
    batches = [batch_from_steps("actor-a", seq, steps[i : i + 5]) for seq, i in enumerate(range(0, 20, 5))]
    garbage = [b"\x00\x01", b"", encode(SampleRequest("l", 3)), encode(batches[0])[:-7]]
    for payload in [encode(batches[0]), *garbage, encode(batches[0]), *(encode(b) for b in batches[1:])]:
        actor.publish(topics.transitions(RUN), payload)
    _wait(lambda: len(acks) == 5)
    assert sorted((a.seq, a.duplicate) for a in acks) == [
        (0, False),
        (0, True),
        (1, False),
        (2, False),
        (3, False),
    ]
    assert len(service.core.store) == 20
    assert sum(service.rejected.values()) == len(garbage) and "wrong_type" in service.rejected
    (reply,) = actor.query(topics.sample(RUN), encode(SampleRequest("learner", 8)), timeout=5)
    batch = decode(reply, SampleBatch)
    assert len(batch.transitions) == 8 and batch.replay_size == 20
    assert actor.query(topics.sample(RUN), b"junk", timeout=1) == []  # an error reply, and still serving
    assert len(actor.query(topics.sample(RUN), encode(SampleRequest("learner", 2)), timeout=5)) == 1
    service.close()
    actor.close()


def test_a_sample_request_over_the_limit_is_refused_before_anything_is_drawn(
    tmp_path: Path, steps: list[Step]
) -> None:
    network = InProcessNetwork()
    core = ReplayCore(tmp_path, 1000)
    core.insert(batch_from_steps("actor-a", 0, steps[:4]))
    service = ReplayService(InProcessBus(network), RUN, core, sample_timeout=1, max_sample=16)
    learner = InProcessBus(network)
    assert learner.query(topics.sample(RUN), encode(SampleRequest("learner", 300_000)), timeout=2) == []
    assert service.rejected["too_many"] == 1 and service.served == 0
    (reply,) = learner.query(topics.sample(RUN), encode(SampleRequest("learner", 16)), timeout=5)
    assert len(decode(reply, SampleBatch).transitions) == 16  # the limit itself is served
    service.close()
    learner.close()


def test_a_conflicting_batch_is_counted_and_left_unacknowledged(tmp_path: Path, steps: list[Step]) -> None:
    network = InProcessNetwork()
    service = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 1000))
    actor = InProcessBus(network)
    acks: list[Ack] = []
    actor.subscribe(topics.acks(RUN, "actor-a"), lambda key, payload: acks.append(decode(payload, Ack)))
    real = [batch_from_steps("actor-a", seq, steps[5 * seq : 5 * seq + 5]) for seq in range(2)]
    forged = batch_from_steps("actor-a", 1, steps[10:15])
    for batch in (real[0], forged, real[1], real[1]):
        actor.publish(topics.transitions(RUN), encode(batch))
    _wait(lambda: service.rejected["conflict"] == 2)
    assert [(a.seq, a.duplicate) for a in acks] == [(0, False), (1, False)]  # the forger's, not the real 1
    assert service.core.conflicts == 2 and service.acked == 2
    service.close()
    actor.close()


def test_the_rate_limiter_holds_samples_until_enough_is_in(tmp_path: Path, steps: list[Step]) -> None:
    network = InProcessNetwork()
    limiter = SamplesPerInsert(ratio=1.0, min_size=10, tolerance=4)
    service = ReplayService(
        InProcessBus(network), RUN, ReplayCore(tmp_path, 1000, limiter), sample_timeout=0.2
    )
    learner = InProcessBus(network)
    assert learner.query(topics.sample(RUN), encode(SampleRequest("l", 4)), timeout=2) == []  # below min size
    learner.publish(topics.transitions(RUN), encode(batch_from_steps("a", 0, steps[:12])))
    _wait(lambda: service.acked == 1)
    assert len(learner.query(topics.sample(RUN), encode(SampleRequest("l", 4)), timeout=2)) == 1
    service.close()
    learner.close()


def test_metrics_follow_what_the_service_did(tmp_path: Path, steps: list[Step]) -> None:
    network = InProcessNetwork()
    service = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 1000), sample_timeout=1)
    actor = InProcessBus(network)
    batch = batch_from_steps("a", 0, steps[:6])
    for payload in (encode(batch), encode(batch), b"junk"):
        actor.publish(topics.transitions(RUN), payload)
    _wait(lambda: service.acked == 2 and sum(service.rejected.values()) == 1)
    assert len(actor.query(topics.sample(RUN), encode(SampleRequest("l", 3)), timeout=5)) == 1
    text = generate_latest(service.metrics.registry).decode()
    values = {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for family in text_string_to_metric_families(text)
        for s in family.samples
    }
    assert values[("inet_replay_inserts_total", ())] == 6
    assert values[("inet_replay_batches_total", (("result", "duplicate"),))] == 1
    assert values[("inet_replay_rejected_total", (("reason", "not_msgpack"),))] == 1
    assert values[("inet_replay_samples_total", ())] == 3 and values[("inet_replay_size", ())] == 6
    assert values[("inet_replay_samples_per_insert", ())] == 0.5
    assert all(name.startswith("inet_") for name, _ in values if not name.startswith(("python_", "process_")))
    service.close()
    actor.close()


def test_every_kind_of_bad_message_on_both_keys_is_refused_and_counted(
    tmp_path: Path, steps: list[Step]
) -> None:
    network = InProcessNetwork()
    service = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 1000), sample_timeout=1)
    client = InProcessBus(network)
    good = encode(batch_from_steps("a", 0, steps[:4]))
    bad = bad_payloads(good, DEFAULT_MAX_BYTES)
    for payload in bad.values():
        client.publish(topics.transitions(RUN), payload)
    _wait(lambda: sum(service.rejected.values()) == len(bad))
    assert dict(service.rejected) == {"not_msgpack": 2, "bad_version": 1, "wrong_type": 1, "too_large": 1}
    for payload in bad_payloads(encode(SampleRequest("l", 2)), DEFAULT_MAX_BYTES).values():
        assert client.query(topics.sample(RUN), payload, timeout=2) == []  # an error reply each
    assert sum(service.rejected.values()) == 2 * len(bad)
    client.publish(topics.transitions(RUN), good)  # and it still stores and serves
    _wait(lambda: service.acked == 1)
    assert len(client.query(topics.sample(RUN), encode(SampleRequest("l", 2)), timeout=5)) == 1
    service.close()
    client.close()


def test_inserts_waiting_in_the_limiter_never_hold_the_bus_and_overflow_is_left_unacked(
    tmp_path: Path, steps: list[Step]
) -> None:
    network = InProcessNetwork()
    limiter = SamplesPerInsert(ratio=1.0, min_size=4, tolerance=4)
    core = ReplayCore(tmp_path, 1000, limiter)
    service = ReplayService(
        InProcessBus(network), RUN, core, sample_timeout=0.2, insert_timeout=30, queue_size=1
    )
    client = InProcessBus(network)
    batches = [batch_from_steps("a", seq, steps[4 * seq : 4 * seq + 4]) for seq in range(6)]
    for seq, batch in enumerate(batches):  # 0 and 1 go in, 2 waits in the limiter, 3 in the queue,
        client.publish(topics.transitions(RUN), encode(batch))  # 4 and 5 overflow
        if seq < 2:
            _wait(lambda seq=seq: service.acked == seq + 1)
        else:
            time.sleep(0.2)  # the worker has taken the batch, or the queue holds it
    _wait(lambda: service.rejected["overloaded"] == 2)
    assert service.rejected["overloaded"] == 2 and service.acked == 2
    # The bus still delivers: samples are served while an insert waits, and each one lets inserts on.
    for _ in range(2):
        assert len(client.query(topics.sample(RUN), encode(SampleRequest("l", 4)), timeout=5)) == 1
    _wait(lambda: service.acked == 4)
    assert service.acked == 4 and len(core.store) == 16
    service.close()
    client.close()


@pytest.mark.parametrize("kind", list(SPOILS))
def test_a_batch_with_one_bad_row_is_refused_whole_and_its_actor_sees_it_unacked(
    tmp_path: Path, steps: list[Step], kind: str, caplog: pytest.LogCaptureFixture
) -> None:
    network = InProcessNetwork()
    service = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 1000))
    actor = InProcessBus(network)
    outbox = Outbox("actor-a", resend_after=1.0)
    actor.subscribe(topics.acks(RUN, "actor-a"), lambda key, payload: outbox.ack(decode(payload, Ack)))
    batch = outbox.add(steps[:8], now=0.0)
    bad, row = spoiled(batch, kind)
    with caplog.at_level(logging.WARNING, logger="services.replay.service"):
        actor.publish(topics.transitions(RUN), encode(bad))
        _wait(lambda: sum(service.rejected.values()) == 1)
    # A short mask is no Transition at all: the codec refuses it before the check sees it.
    reason = "bad_field" if kind == "mask_size" else "bad_row"
    assert dict(service.rejected) == {reason: 1}
    named = (
        f"transitions[{row}]: {SPOILS[kind]}" if kind == "mask_size" else f"field {SPOILS[kind]}: row {row}"
    )
    assert named in caplog.text, caplog.text
    assert len(service.core.store) == 0 and len(service.core.journal) == 0 and service.acked == 0
    assert (len(outbox), outbox.acked) == (1, 0)  # the actor's counters: sent and not acknowledged
    (resend,) = outbox.due(now=1.0)  # the actor's own batch under that seq goes through
    actor.publish(topics.transitions(RUN), encode(resend))
    _wait(lambda: outbox.acked == 1)
    assert (len(outbox), outbox.acked, len(service.core.store)) == (0, 1, 8)
    service.close()
    actor.close()


def test_a_shard_hears_and_serves_on_its_own_keys_only(tmp_path: Path, steps: list[Step]) -> None:
    network = InProcessNetwork()
    shards = [
        ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path / str(k), 100), name=f"r{k}", shard=k)
        for k in range(2)
    ]
    actor = InProcessBus(network)
    acks: list[Ack] = []
    actor.subscribe(topics.acks(RUN, "actor-a"), lambda key, payload: acks.append(decode(payload, Ack)))
    actor.publish(topics.transitions(RUN, 1), encode(batch_from_steps("actor-a", 0, steps[:4])))
    actor.publish(topics.transitions(RUN), encode(batch_from_steps("actor-a", 1, steps[4:8])))  # no one's
    _wait(lambda: len(acks) == 1)
    time.sleep(0.1)
    assert [(a.seq, a.accepted) for a in acks] == [(0, 4)]
    assert [len(s.core.store) for s in shards] == [0, 4]
    (reply,) = actor.query(topics.sample(RUN, 1), encode(SampleRequest("learner", 2)), timeout=5)
    assert decode(reply, SampleBatch).replay_size == 4
    assert actor.query(topics.sample(RUN), encode(SampleRequest("learner", 2)), timeout=0.5) == []
    for service in shards:
        service.close()
    actor.close()
