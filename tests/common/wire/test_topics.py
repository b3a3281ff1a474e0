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
