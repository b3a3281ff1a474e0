"""Attacks through a batch's `actor_run_id`, the one received string the replay builds a key from.

The replay acknowledges a batch on `inet/<run>/acks/<actor_run_id>`. Each test has its own router and
replay (no actor: the attacker's batches are made from nothing, `attacker.scratch_batch`): before run
ids were bounded (`common.wire.messages.MAX_ID`, key-chunk characters only), these attacks stopped the
replay's insert worker, or the whole process (a 6 MB key panics inside zenoh).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.security import attacker as wire
from tests.security.attacker import Attacker, Inbox, Key
from tests.security.harness import Run, replay_alone, wait_for

pytestmark = pytest.mark.slow
RUN = "ids"


@pytest.fixture
def unsigned(tmp_path: Path) -> Iterator[Run]:
    with replay_alone(tmp_path, RUN, signed=False) as run:
        yield run


@pytest.fixture
def signed(tmp_path: Path) -> Iterator[Run]:
    with replay_alone(tmp_path, RUN, signed=True) as run:
        yield run


def _client(run: Run) -> tuple[Attacker, Inbox]:
    client = Attacker(run.endpoint, RUN)
    acks = client.listen(f"inet/{RUN}/acks/**")
    client.wait_matched(wire.transitions_key(RUN))
    return client, acks


def _acked(acks: Inbox, actor_run_id: str) -> bool:
    return any(key == wire.acks_key(RUN, actor_run_id) for key, _ in acks.snapshot())


def _still_stores(
    run: Run, client: Attacker, acks: Inbox, sign=lambda body: body, name: str = "honest"
) -> None:
    """A well-formed batch sent after the attack is stored and acknowledged."""
    honest = wire.fake_run_id(name)
    client.publish(
        wire.transitions_key(RUN), sign(wire.encode("TransitionBatch", wire.scratch_batch(honest, 0)))
    )
    wait_for(lambda: _acked(acks, honest), 5, "a well-formed batch acknowledged after the attack", run)


def test_the_replay_takes_a_batch_made_from_nothing(unsigned: Run) -> None:
    """The control: the attacker's scratch batches are well formed, so the tests below see the attack."""
    client, acks = _client(unsigned)
    try:
        with unsigned.bounded():
            _still_stores(unsigned, client, acks)
        assert unsigned.replay.value("inet_replay_inserts_total") == 4
    finally:
        client.close()


@pytest.mark.parametrize("actor_run_id", ["mallory/x-0badf00d", ""])
def test_a_run_id_that_is_no_key_chunk_does_not_stop_the_replay(unsigned: Run, actor_run_id: str) -> None:
    client, acks = _client(unsigned)
    try:
        with unsigned.bounded():
            body = wire.scratch_batch(actor_run_id, 0)
            client.publish(wire.transitions_key(RUN), wire.encode("TransitionBatch", body))
            _still_stores(unsigned, client, acks)
    finally:
        client.close()


def test_a_run_id_of_6_mb_does_not_kill_the_replay(unsigned: Run) -> None:
    client, acks = _client(unsigned)
    try:
        with unsigned.bounded():
            body = wire.scratch_batch("x" * (6 * 2**20), 0)
            client.publish(wire.transitions_key(RUN), wire.encode("TransitionBatch", body))
            _still_stores(unsigned, client, acks)
    finally:
        client.close()


def test_with_signatures_an_actor_key_cannot_stop_the_replay(signed: Run) -> None:
    assert signed.keys is not None
    stolen = Key.load(signed.keys / "actor1.key")
    client, acks = _client(signed)
    try:
        with signed.bounded():
            body = wire.scratch_batch("actor1-/x", 0)
            client.publish(wire.transitions_key(RUN), stolen.sign(wire.encode("TransitionBatch", body)))
            _still_stores(signed, client, acks, sign=stolen.sign, name="actor1")
    finally:
        client.close()


def test_a_conflict_quotes_at_most_40_characters_of_the_run_id(unsigned: Run) -> None:
    client, acks = _client(unsigned)
    long_id = "mallory" + "x" * 100 + "-0badf00d"  # run ids are at most 128 characters
    try:
        with unsigned.bounded():
            first = wire.scratch_batch(long_id, 0)
            other = wire.scratch_batch(long_id, 0)
            other["transitions"][0]["reward"] = 5.0  # the same (actor_run_id, seq), other content
            client.publish(wire.transitions_key(RUN), wire.encode("TransitionBatch", first))
            client.publish(wire.transitions_key(RUN), wire.encode("TransitionBatch", other))
            wait_for(lambda: unsigned.replay.rejected("conflict") >= 1, 15, "the conflict counted", unsigned)
            _still_stores(unsigned, client, acks)
        quoted = max(len(m) for m in re.findall("x+", unsigned.replay.log.read_text()))
        assert quoted <= 40, f"the log quotes {quoted} characters of the run id"
    finally:
        client.close()
