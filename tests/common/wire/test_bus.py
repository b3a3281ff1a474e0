"""One behavioural suite for both buses: InProcessBus, and ZenohBus through a router on 127.0.0.1."""

from __future__ import annotations

import json
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from common.wire import topics
from common.wire.bus import Bus
from common.wire.inprocess import InProcessBus, InProcessNetwork
from common.wire.zenoh_bus import ZenohBus, zenoh_config

Connect = Callable[..., Bus]
"""Opens a session; `shared_memory=False` turns zenoh's shared-memory transport off for it."""

WAIT = 5.0
"""Seconds any condition below may take before the test fails (they take milliseconds)."""


def wait_for(condition: Callable[[], object], timeout: float = WAIT) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"not true within {timeout} s")
        time.sleep(0.005)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = ZenohBus(mode="router", listen=[endpoint])
    yield endpoint
    bus.close()


@pytest.fixture(params=["inprocess", "zenoh"])
def connect(request: pytest.FixtureRequest) -> Iterator[Connect]:
    """Opens sessions on one bus: a shared InProcessNetwork, or zenoh clients of the router."""
    opened: list[Bus] = []
    network = InProcessNetwork()

    def open_session(shared_memory: bool = True) -> Bus:
        if request.param == "inprocess":
            bus: Bus = InProcessBus(network)
        else:
            own = None
            if not shared_memory:
                own = request.getfixturevalue("tmp_path") / "no-shm.json5"
                own.write_text(json.dumps({"transport": {"shared_memory": {"enabled": False}}}))
            endpoint = request.getfixturevalue("router")
            bus = ZenohBus(mode="client", connect=[endpoint], config_file=own)
        opened.append(bus)
        return bus

    yield open_session
    for bus in opened:
        bus.close()


@pytest.fixture
def run(request: pytest.FixtureRequest) -> str:
    """A run name of its own per test, so tests sharing the router never hear each other."""
    return f"t{abs(hash(request.node.nodeid)) % 10**8}"


def collect(bus: Bus, key_expr: str) -> list[tuple[str, bytes]]:
    got: list[tuple[str, bytes]] = []
    bus.subscribe(key_expr, lambda key, payload: got.append((key, payload)))
    return got


def test_subscribers_get_every_message_in_order(connect: Connect, run: str) -> None:
    sender, receiver = connect(), connect()
    key = topics.transitions(run)
    got = collect(receiver, key)
    wait_for(lambda: sender.matched(key))
    for i in range(300):
        sender.publish(key, i.to_bytes(4, "little"))
    wait_for(lambda: len(got) == 300)
    assert [int.from_bytes(p, "little") for _, p in got] == list(range(300))
    assert {k for k, _ in got} == {key}


def test_reliable_publishing_to_a_slow_subscriber_loses_nothing(connect: Connect, run: str) -> None:
    # Without shared memory: zenoh's reliability does not hold for shared-memory payloads while the
    # receiving thread stalls past its watchdog's 100 ms (eclipse-zenoh/zenoh#2628), and this
    # subscriber stalls it on purpose (seen here once in about 13 loaded runs: a payload out of
    # place). The services do not rely on it: acks and resends, docs/wire.md "Delivery".
    sender, receiver = connect(shared_memory=False), connect(shared_memory=False)
    key = topics.transitions(run)
    got: list[int] = []

    def slow(_: str, payload: bytes) -> None:
        if len(got) < 20:
            time.sleep(0.01)  # the sender outruns it, so its queues fill
        got.append(int.from_bytes(payload[:4], "little"))

    receiver.subscribe(key, slow)
    wait_for(lambda: sender.matched(key))
    count, filler = 2000, bytes(20_000)
    for i in range(count):
        sender.publish(key, i.to_bytes(4, "little") + filler, reliable=True)
    wait_for(lambda: len(got) == count, timeout=20.0)
    assert got == list(range(count))


def test_wildcards_and_best_effort_telemetry(connect: Connect, run: str) -> None:
    sender, receiver = connect(), connect()
    got = collect(receiver, topics.status_all(run))
    first, second = topics.status(run, "actor", "0"), topics.status(run, "learner", "0")
    wait_for(lambda: sender.matched(first) and sender.matched(second))
    sender.publish(first, b"a", reliable=False)
    sender.publish(second, b"b", reliable=False)
    wait_for(lambda: len(got) == 2)  # nothing is congested, so nothing drops
    assert sorted(got) == [(first, b"a"), (second, b"b")]
    assert not sender.matched(topics.eval_reports(run))


def test_a_raising_callback_does_not_stop_delivery(connect: Connect, run: str) -> None:
    sender, receiver = connect(), connect()
    key = topics.eval_reports(run)
    got: list[bytes] = []

    def fragile(_: str, payload: bytes) -> None:
        if payload == b"bad":
            raise RuntimeError("a receiver's bug")
        got.append(payload)

    receiver.subscribe(key, fragile)
    wait_for(lambda: sender.matched(key))
    for payload in (b"one", b"bad", b"two"):
        sender.publish(key, payload)
    wait_for(lambda: got == [b"one", b"two"])


def test_an_unsubscribed_handle_hears_nothing_more(connect: Connect, run: str) -> None:
    sender, receiver = connect(), connect()
    key = topics.acks(run, "actor-1")
    got: list[bytes] = []
    handle = receiver.subscribe(key, lambda _, payload: got.append(payload))
    wait_for(lambda: sender.matched(key))
    sender.publish(key, b"heard")
    wait_for(lambda: got == [b"heard"])
    handle.close()
    handle.close()
    wait_for(lambda: not sender.matched(key))
    sender.publish(key, b"unheard")
    time.sleep(0.1)
    assert got == [b"heard"]


def ask(bus: Bus, key: str, payload: bytes, timeout: float = 1.0) -> list[bytes]:
    """Query until a queryable answers (a new queryable takes a moment to be known through a router)."""
    replies: list[bytes] = []

    def answered() -> bool:
        replies[:] = bus.query(key, payload, timeout=timeout)
        return bool(replies)

    wait_for(answered)
    return replies


def test_a_query_gets_the_queryables_reply(connect: Connect, run: str) -> None:
    learner, replay = connect(), connect()
    key = topics.sample(run)
    replay.declare_queryable(key, lambda payload: b"batch for " + payload)
    assert ask(learner, key, b"64") == [b"batch for 64"]
    assert learner.query(key, b"", timeout=1.0) == [b"batch for "]


def test_a_query_without_an_answer_returns_empty_within_its_timeout(connect: Connect, run: str) -> None:
    learner, replay = connect(), connect()
    slow_key, failing_key = topics.sample(run), topics.weights_latest(run)
    start = time.monotonic()
    assert learner.query(slow_key, b"", timeout=0.5) == []
    assert time.monotonic() - start < 2.0
    release = threading.Event()

    def slow(payload: bytes) -> bytes:
        return b"pong" if payload == b"ping" else b"late" if release.wait(3.0) else b""

    def failing(payload: bytes) -> bytes:
        if payload == b"ping":
            return b"pong"
        raise RuntimeError("a handler's bug")

    replay.declare_queryable(slow_key, slow)
    replay.declare_queryable(failing_key, failing)
    assert ask(learner, slow_key, b"ping") == ask(learner, failing_key, b"ping") == [b"pong"]
    start = time.monotonic()
    assert learner.query(slow_key, b"", timeout=0.3) == []
    assert time.monotonic() - start < 2.0
    release.set()
    assert learner.query(failing_key, b"", timeout=1.0) == []
    assert learner.query(failing_key, b"ping", timeout=1.0) == [b"pong"]  # the queryable lives on


def test_liveliness_tokens_appear_and_vanish_with_their_session(connect: Connect, run: str) -> None:
    watcher, early, late = connect(), connect(), connect()
    early_key, late_key = topics.liveliness(run, "replay", "0"), topics.liveliness(run, "actor", "3")
    early.declare_token(early_key)
    events: list[tuple[str, bool]] = []
    watcher.subscribe_liveliness(topics.liveliness_all(run), lambda key, alive: events.append((key, alive)))
    wait_for(lambda: (early_key, True) in events)  # present before the watcher: reported from history
    token = late.declare_token(late_key)
    wait_for(lambda: (late_key, True) in events)
    token.close()
    wait_for(lambda: (late_key, False) in events)
    early.close()
    wait_for(lambda: (early_key, False) in events)
    assert [topics.parse_liveliness(run, key) for key, _ in events] == [
        ("replay", "0"),
        ("actor", "3"),
        ("actor", "3"),
        ("replay", "0"),
    ]


def test_a_closed_session_refuses_work(connect: Connect, run: str) -> None:
    bus = connect()
    bus.close()
    bus.close()
    with pytest.raises(RuntimeError, match="closed"):
        bus.publish(topics.transitions(run), b"x")
    with pytest.raises(RuntimeError, match="closed"):
        bus.subscribe(topics.transitions(run), lambda key, payload: None)


def test_zenoh_configs_name_their_endpoints_and_scout_nothing() -> None:
    config = zenoh_config(mode="peer", listen=["tcp/127.0.0.1:7447"])
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    assert json.loads(config.get_json("scouting/gossip/enabled")) is False
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("connect/endpoints")) == []
    assert json.loads(config.get_json("transport/shared_memory/enabled")) is True
    with pytest.raises(ValueError, match="connect to"):
        zenoh_config(mode="client")
    with pytest.raises(ValueError, match="mode"):
        zenoh_config(mode="server", connect=["tcp/127.0.0.1:7447"])


def test_a_config_file_keeps_its_own_shared_memory_setting(tmp_path: Path) -> None:
    own = tmp_path / "zenoh.json5"
    own.write_text("{transport: {shared_memory: {enabled: false}}}")
    config = zenoh_config(mode="client", connect=["tcp/127.0.0.1:7447"], config_file=own)
    assert json.loads(config.get_json("transport/shared_memory/enabled")) is False


def test_the_in_process_bus_refuses_wildcard_publications() -> None:
    with InProcessBus() as bus, pytest.raises(ValueError, match="not a concrete key"):
        bus.publish("inet/*/transitions", b"")
