"""Sampling across replay shards: the batch split evenly over rounds, the answers merged into one batch."""

from __future__ import annotations

from dataclasses import replace

import pytest

from common.wire.messages import SampleBatch
from services.learner.shards import Rests, merge, split
from tests.conftest import Sampler


def test_a_split_is_even_and_turns_the_remainder_over_the_shards() -> None:
    assert split(64, 1) == [64]
    assert split(64, 2) == [32, 32]
    assert split(64, 3, offset=0) == [22, 21, 21]
    assert split(64, 3, offset=1) == [21, 22, 21]
    assert split(2, 4, offset=3) == [1, 0, 0, 1]  # more shards than transitions: some are not asked
    for offset in range(12):
        assert sum(split(10, 4, offset)) == 10
    per_shard = [sum(split(10, 4, offset)[shard] for offset in range(4)) for shard in range(4)]
    assert per_shard == [10, 10, 10, 10]  # over a turn of rounds each shard gives as much


@pytest.mark.parametrize(("count", "shards"), [(0, 2), (4, 0), (-1, 1)])
def test_a_split_of_nothing_or_over_nothing_is_refused(count: int, shards: int) -> None:
    with pytest.raises(ValueError, match="a split needs count >= 1 and shards >= 1"):
        split(count, shards)


def test_merged_answers_keep_every_transition_and_each_image_once(sample: Sampler) -> None:
    first, second = sample(6, start=0), sample(6, start=3)  # rows 3-5 in both: their images too
    merged = merge([first, second], inserted_total=1234)
    assert merged.transitions == first.transitions + second.transitions
    keys = [(i.episode_id, i.digest) for i in merged.instructions]
    assert len(keys) == len(set(keys))
    assert set(keys) == {(i.episode_id, i.digest) for i in (*first.instructions, *second.instructions)}
    assert merged.replay_size == first.replay_size + second.replay_size
    assert merged.inserted_total == 1234
    assert isinstance(merge([replace(first, transitions=())], 0), SampleBatch)  # an empty answer merges


def test_merging_no_answers_is_refused() -> None:
    with pytest.raises(ValueError, match="no shard answered"):
        merge([], 0)


def test_a_shard_that_gives_nothing_rests_twice_as_long_each_time_up_to_the_longest() -> None:
    rests = Rests(3, first=1.0, longest=3.0)
    assert rests.asked(0.0) == [0, 1, 2] and not rests.on_trial(1)
    rests.answered(1, False, now=0.0)
    assert rests.asked(0.5) == [0, 2] and rests.on_trial(1)
    assert rests.asked(1.0) == [0, 1, 2]  # its rest is over: on trial
    rests.answered(1, False, now=1.0)
    assert rests.asked(2.9) == [0, 2] and rests.asked(3.0) == [0, 1, 2]  # 2 s
    for now in (3.0, 6.0):
        rests.answered(1, False, now=now)
    assert rests.asked(8.9) == [0, 2] and rests.asked(9.0) == [0, 1, 2]  # capped at 3 s
    rests.answered(1, True, now=9.0)
    assert not rests.on_trial(1) and rests.asked(9.0) == [0, 1, 2]


def test_when_every_shard_rests_all_are_asked() -> None:
    rests = Rests(2, first=5.0, longest=5.0)
    rests.answered(0, False, now=0.0)
    rests.answered(1, False, now=0.0)
    assert rests.asked(1.0) == [0, 1]  # never a round that asks nobody
