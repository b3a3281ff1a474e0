"""Key expressions: every key under inet/<run>/, names validated, liveliness keys parsed back."""

from __future__ import annotations

import pytest

from common.wire import topics
from common.wire.inprocess import key_matches


def test_keys_live_under_the_run() -> None:
    assert topics.transitions("r1") == "inet/r1/transitions"
    assert topics.acks("r1", "actor-7f") == "inet/r1/acks/actor-7f"
    assert topics.weights("r1") == "inet/r1/weights/data"
    assert topics.weights_announce("r1") == "inet/r1/weights/announce"
    assert topics.weights_latest("r1") == "inet/r1/weights/latest"
    assert topics.sample("r1") == "inet/r1/replay/sample"
    assert topics.eval_reports("r1") == "inet/r1/eval/reports"
    assert topics.status("r1", "actor", "3") == "inet/r1/status/actor/3"
    assert topics.liveliness("r1", "learner", "0") == "inet/r1/alive/learner/0"


def test_the_wildcards_match_their_keys_only() -> None:
    assert key_matches(topics.status_all("r1"), topics.status("r1", "actor", "3"))
    assert not key_matches(topics.status_all("r1"), topics.status("r2", "actor", "3"))
    assert key_matches(topics.liveliness_all("r1"), topics.liveliness("r1", "replay", "0"))
    assert key_matches(topics.liveliness_all("r1", "actor"), topics.liveliness("r1", "actor", "9"))
    assert not key_matches(topics.liveliness_all("r1", "actor"), topics.liveliness("r1", "replay", "0"))
    assert not key_matches(topics.weights("r1"), topics.weights_latest("r1"))


@pytest.mark.parametrize("bad", ["", "a*", "a/b", "$x", "a#", "what?", "has space", "tab\t", "**"])
def test_names_that_would_change_a_key_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="run name"):
        topics.transitions(bad)
    with pytest.raises(ValueError, match="actor_run_id name"):
        topics.acks("r1", bad)
    with pytest.raises(ValueError, match="role name"):
        topics.liveliness("r1", bad, "0")
    with pytest.raises(ValueError, match="instance name"):
        topics.status("r1", "actor", bad)


def test_a_name_must_be_a_string() -> None:
    with pytest.raises(ValueError, match="non-empty string"):
        topics.transitions(7)  # type: ignore[arg-type]


def test_liveliness_keys_parse_back() -> None:
    assert topics.parse_liveliness("r1", topics.liveliness("r1", "actor", "a-3")) == ("actor", "a-3")
    for key in (
        "inet/r2/alive/actor/3",
        "inet/r1/alive/actor",
        "inet/r1/alive/actor/3/x",
        "inet/r1/status/a/b",
    ):
        with pytest.raises(ValueError, match="not a liveliness key"):
            topics.parse_liveliness("r1", key)


def test_a_sharded_run_keys_each_replay_shard_by_its_index() -> None:
    assert topics.transitions("r1", 0) == "inet/r1/transitions/0"
    assert topics.transitions("r1", 63) == "inet/r1/transitions/63"
    assert topics.sample("r1", 2) == "inet/r1/replay/sample/2"
    assert not key_matches(topics.transitions("r1"), topics.transitions("r1", 0))  # shards never overhear
    assert not key_matches(topics.sample("r1", 0), topics.sample("r1", 1))
    assert topics.kind(topics.transitions("r1", 3)) == "transitions"
    assert topics.kind(topics.sample("r1", 3)) == "sample"


@pytest.mark.parametrize("bad", [-1, 64, True, 1.0, "1"])
def test_a_shard_outside_the_range_is_refused(bad: object) -> None:
    with pytest.raises(ValueError, match="replay shard is an int in 0..63"):
        topics.transitions("r1", bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="replay shard is an int in 0..63"):
        topics.sample("r1", bad)  # type: ignore[arg-type]


def test_actors_spread_over_the_shards_and_keep_theirs() -> None:
    ids = [f"actor{i}-{i * 7919:08x}" for i in range(400)]
    assert {topics.shard_of(i, 1) for i in ids} == {None}  # unsharded: today's keys
    found = [topics.shard_of(i, 4) for i in ids]
    assert found == [topics.shard_of(i, 4) for i in ids]  # stable (crc32, not Python's salted hash)
    assert all(60 <= found.count(shard) <= 140 for shard in range(4))
    assert topics.shard_of("actor0-0000abcd", 4) == 2  # the same in every process and release
    for bad in (0, 65, True):
        with pytest.raises(ValueError, match="replay shards must be an int in 1..64"):
            topics.shard_of("a-1", bad)  # type: ignore[arg-type]
