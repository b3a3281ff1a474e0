"""The actor on a bus: batches acked once by a real replay, weights fetched and followed, bad input."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

from common.env.break_and_make import BreakAndMakeEnv
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.policy.weights import WEIGHTS_MAX_BYTES, to_weights
from common.rollout.pool import EnvPool
from common.wire import topics
from common.wire.codec import DEFAULT_MAX_BYTES, encode
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.messages import Ack
from services.actor.core import ActorCore
from services.actor.outbox import Outbox
from services.actor.service import ActorService
from services.replay.core import ReplayCore
from services.replay.service import ReplayService
from tests.fakes import FakeRenderer
from tests.helpers import bad_payloads

RUN = "test"


def _core(name: str = "actor-t", resend_after: float = 2.0, max_pending: int = 64) -> ActorCore:
    pool = EnvPool([BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2") for _ in range(2)], seed=5)
    outbox = Outbox(name, resend_after=resend_after, max_backoff=resend_after, max_pending=max_pending)
    return ActorCore(pool, outbox, alpha=0.5, batch_size=4)


def _until(
    condition: Callable[[], bool], act: Callable[[], object] = lambda: None, seconds: float = 10.0
) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        act()
        time.sleep(0.005)


def _acks_arrived(actor: ActorService, count: int) -> bool:
    """The replay counts acks it sent; they reach the actor's queue on the bus's own thread, later."""
    return actor.core.outbox.acked + actor._acks.qsize() == count


def test_every_batch_reaches_the_replay_exactly_once(tmp_path: Path) -> None:
    network = InProcessNetwork()
    replay = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 10_000))
    actor = ActorService(InProcessBus(network), RUN, _core(), weights_timeout=0.1)
    for _ in range(20):  # 40 steps: 10 batches
        actor.step()
    _until(lambda: replay.acked == 10 and _acks_arrived(actor, 10))
    actor.step()
    assert len(actor.core.outbox) == 0 and actor.core.outbox.acked == 10
    assert len(replay.core.store) == 40 and replay.core.store.inserted == 40
    assert actor.metrics.env_steps._value.get() == 42
    replay.close()
    actor.close()


def test_a_late_joiner_fetches_the_current_weights_and_follows_new_ones() -> None:
    network = InProcessNetwork()
    learner = InProcessBus(network)
    model = InstructioNet(preset("tiny"))
    learner.declare_queryable(
        topics.weights_latest(RUN), lambda _: encode(to_weights(model, "l", 3), max_bytes=WEIGHTS_MAX_BYTES)
    )
    actor = ActorService(InProcessBus(network), RUN, _core())
    actor.step()
    assert actor.core.policy_version == 3
    learner.publish(topics.weights(RUN), encode(to_weights(model, "l", 5), max_bytes=WEIGHTS_MAX_BYTES))
    _until(lambda: actor.core.policy_version == 5, actor.step)
    learner.publish(topics.weights(RUN), encode(to_weights(model, "l", 4), max_bytes=WEIGHTS_MAX_BYTES))
    for _ in range(3):
        actor.step()
    assert actor.core.policy_version == 5 and actor.metrics.weights_loaded._value.get() == 2  # 4 is older
    actor.close()


def test_bad_messages_on_every_subscribed_key_are_counted_and_stepping_goes_on() -> None:
    network = InProcessNetwork()
    sender = InProcessBus(network)
    weights = encode(to_weights(InstructioNet(preset("tiny")), "l", 1), max_bytes=WEIGHTS_MAX_BYTES)
    limit = len(weights) + 16  # a 1 GiB oversized payload took longer to allocate than the test waits
    actor = ActorService(InProcessBus(network), RUN, _core(), weights_timeout=0.1, max_bytes=limit)
    keys = {
        topics.acks(RUN, "actor-t"): bad_payloads(encode(Ack("actor-t", 0, 4, False)), DEFAULT_MAX_BYTES),
        topics.weights(RUN): bad_payloads(weights, limit),
    }
    sent = 0
    for key, payloads in keys.items():
        for payload in payloads.values():
            sender.publish(key, payload)
            sent += 1
    _until(lambda: sum(actor.rejected.values()) == sent)
    assert set(actor.rejected) == {"not_msgpack", "bad_version", "wrong_type", "too_large"}
    assert actor.step() and actor.core.steps == 2
    actor.close()


def test_with_no_replay_the_actor_blocks_then_resends_everything_once_one_comes(tmp_path: Path) -> None:
    network = InProcessNetwork()
    actor = ActorService(
        InProcessBus(network), RUN, _core(resend_after=0.05, max_pending=2), weights_timeout=0.1
    )
    while actor.step():
        pass
    assert actor.core.steps == 8 and len(actor.core.outbox) == 2 and not actor.step()  # backpressure
    replay = ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path, 1000))
    _until(lambda: len(actor.core.outbox) == 0 and replay.acked >= 2, actor.step)
    assert actor.metrics.batches.labels("resent")._value.get() >= 2 and len(replay.core.store) >= 8
    stop = threading.Event()
    worker = threading.Thread(target=actor.run_until, args=(stop,))
    worker.start()
    time.sleep(0.3)
    stop.set()
    worker.join(timeout=10)
    assert not worker.is_alive() and actor.core.steps > 8
    replay.close()
    actor.close()


def test_a_liveliness_token_announces_the_actor_while_it_runs() -> None:
    network = InProcessNetwork()
    seen: list[tuple[str, bool]] = []
    InProcessBus(network).subscribe_liveliness(
        topics.liveliness_all(RUN, "actor"), lambda k, a: seen.append((k, a))
    )
    actor = ActorService(InProcessBus(network), RUN, _core(), weights_timeout=0.1)
    _until(lambda: len(seen) == 1)
    actor.close()
    _until(lambda: len(seen) == 2)
    assert seen == [
        (topics.liveliness(RUN, "actor", "actor-t"), True),
        (topics.liveliness(RUN, "actor", "actor-t"), False),
    ]


def test_actors_of_a_sharded_run_send_to_the_shard_their_run_id_hashes_to(tmp_path: Path) -> None:
    network = InProcessNetwork()
    shards = [
        ReplayService(InProcessBus(network), RUN, ReplayCore(tmp_path / str(k), 1000), name=f"r{k}", shard=k)
        for k in range(2)
    ]
    names = ("actor-d", "actor-a")  # crc32 sends them to shards 1 and 0
    actors = [
        ActorService(InProcessBus(network), RUN, _core(name), weights_timeout=0.1, replay_shards=2)
        for name in names
    ]
    assert [a.shard for a in actors] == [topics.shard_of(name, 2) for name in names] == [1, 0]
    for _ in range(4):  # 8 steps each: 2 batches each
        for actor in actors:
            actor.step()
    _until(lambda: [s.acked for s in shards] == [2, 2] and all(_acks_arrived(a, 2) for a in actors))
    assert ("actor-d", 1) in shards[1].core.seen and ("actor-d", 0) not in shards[0].core.seen
    assert ("actor-a", 1) in shards[0].core.seen and ("actor-a", 0) not in shards[1].core.seen
    for actor in actors:
        actor.step()  # takes its acks
        assert actor.core.outbox.acked == 2 and len(actor.core.outbox) == 0
    for service in (*shards, *actors):
        service.close()
