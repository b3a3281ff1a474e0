"""The replay core: acks after the journal, duplicates stored once, restarts restore everything acked."""

from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.train.transitions import batch_from_steps
from common.wire.codec import decode, encode
from common.wire.messages import TransitionBatch
from services.replay.core import BatchConflict, ReplayCore, SeenBatches
from services.replay.limiter import RateLimitTimeout, SamplesPerInsert
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def steps() -> list[Step]:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-4", split="test")
    found = [s for i in range(3) for s in run_episode(env, ExpertPolicy(), seed=i, index=i, episode_id=i)]
    env.close()
    return found


def _reordered(payload: bytes) -> bytes:
    """The same message, its envelope's keys packed in reverse order."""
    envelope = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    return msgpack.packb(dict(reversed(envelope.items())))


def _batches(steps: list[Step], actor: str = "actor-a", size: int = 8) -> list[TransitionBatch]:
    return [
        batch_from_steps(actor, seq, steps[i : i + size]) for seq, i in enumerate(range(0, len(steps), size))
    ]


def test_inserts_are_acked_once_and_duplicates_store_nothing(tmp_path: Path, steps: list[Step]) -> None:
    core = ReplayCore(tmp_path, capacity=10_000)
    batches = _batches(steps)
    acks = [core.insert(b) for b in batches]
    assert [a.seq for a in acks] == list(range(len(batches))) and not any(a.duplicate for a in acks)
    assert sum(a.accepted for a in acks) == len(steps) == len(core.store)
    again = core.insert(batches[2])  # a resend whose ack was lost
    assert again.duplicate and again.accepted == 0 and len(core.store) == len(steps) and core.duplicates == 1
    other = core.insert(_batches(steps, actor="actor-b")[0])  # the same seq from another actor is new
    assert not other.duplicate and len(core.store) == len(steps) + 8


def test_a_restart_restores_contents_counters_and_deduplication(tmp_path: Path, steps: list[Step]) -> None:
    core = ReplayCore(tmp_path, capacity=10_000)
    batches = _batches(steps)
    # What a sender may put on the wire: the same message with its envelope's keys in another order,
    # other bytes than encode() makes, so only a journal of the payload as received holds these.
    received = [_reordered(encode(b)) for b in batches]
    for i, b in enumerate(batches):  # the service passes what it received; other callers need not
        core.insert(b, payload=received[i] if i % 2 else None)
    journaled = [payload for _, payload in core.journal.records()]
    assert journaled == [received[i] if i % 2 else encode(b) for i, b in enumerate(batches)]
    assert received[1] != encode(batches[1])
    before = core.store.sample(32, np.random.default_rng(0))
    core.close()
    restarted = ReplayCore(tmp_path, capacity=10_000)
    assert len(restarted.store) == len(steps) and restarted.store.inserted == len(steps)
    after = restarted.store.sample(32, np.random.default_rng(0))
    assert [t.image for t in after.transitions] == [t.image for t in before.transitions]
    assert restarted.insert(batches[0]).duplicate  # still known after the restart


def test_a_batch_torn_by_a_crash_is_not_restored_but_acked_ones_are(
    tmp_path: Path, steps: list[Step]
) -> None:
    core = ReplayCore(tmp_path, capacity=10_000, segment_bytes=1 << 30)
    batches = _batches(steps)
    for b in batches[:-1]:
        core.insert(b)
    core.insert(batches[-1])
    core.close()
    (segment,) = (tmp_path / "journal").glob("*.seg")
    segment.write_bytes(segment.read_bytes()[:-100])  # the process died while writing the last batch
    restarted = ReplayCore(tmp_path, capacity=10_000)
    assert len(restarted.store) == len(steps) - len(batches[-1].transitions)
    assert not restarted.insert(batches[-1]).duplicate  # the actor resends it: stored now


def test_eviction_lets_the_journal_drop_old_segments(tmp_path: Path, steps: list[Step]) -> None:
    core = ReplayCore(tmp_path, capacity=16, segment_bytes=1)  # one batch per segment
    for b in _batches(steps):
        core.insert(b)
    assert len(core.store) == 16
    assert len(list((tmp_path / "journal").glob("*.seg"))) <= 3
    core.close()
    assert len(ReplayCore(tmp_path, capacity=16).store) == 16


def test_sampling_and_inserting_follow_the_rate_limiter(tmp_path: Path, steps: list[Step]) -> None:
    limiter = SamplesPerInsert(ratio=1.0, min_size=16, tolerance=8)
    core = ReplayCore(tmp_path, capacity=10_000, limiter=limiter)
    batches = _batches(steps)
    core.insert(batches[0])
    with pytest.raises(RateLimitTimeout):
        core.sample(8, np.random.default_rng(0), timeout=0.05)  # below the minimum size
    core.insert(batches[1])
    core.insert(batches[2])  # 24 in: 8 over the minimum, plus the tolerance
    with pytest.raises(RateLimitTimeout):
        core.insert(batches[3], timeout=0.05)  # the learner has not sampled: actors wait
    assert len(core.sample(16, np.random.default_rng(0)).transitions) == 16
    assert not core.insert(batches[3]).duplicate


def test_seen_batches_fold_into_a_watermark() -> None:
    seen = SeenBatches()
    for seq in (0, 2, 1, 4):
        seen.add("a", seq)
    assert ("a", 1) in seen and ("a", 3) not in seen and ("a", 4) in seen and ("b", 0) not in seen
    assert seen._low["a"] == 3 and seen._above["a"] == {4}


def test_sampling_an_empty_store_without_a_limiter_is_a_rate_limit_refusal(tmp_path: Path) -> None:
    core = ReplayCore(tmp_path, 100)
    with pytest.raises(RateLimitTimeout, match="no transitions stored yet"):
        core.sample(4, np.random.default_rng(0))
    core.close()


def test_a_seq_that_comes_again_with_other_content_is_a_conflict_never_a_duplicate(
    tmp_path: Path, steps: list[Step]
) -> None:
    core = ReplayCore(tmp_path, capacity=10_000)
    real = _batches(steps)[:2]
    forged = TransitionBatch("actor-a", 1, real[0].transitions, real[0].instructions)  # seq 1, seq 0's rows
    core.insert(real[0])
    assert not core.insert(forged).duplicate  # the forger came first: its rows went in under seq 1
    with pytest.raises(BatchConflict, match="actor-a/1 is stored with other content"):
        core.insert(real[1])  # the real seq 1 is refused, not acknowledged as a duplicate
    assert (core.conflicts, core.duplicates) == (1, 0)
    assert core.insert(real[0]).duplicate  # a true resend is still a duplicate
    core.insert(_reordered_batch(real[0]))  # the same content however it was encoded
    assert core.duplicates == 2
    core.close()
    again = ReplayCore(tmp_path, capacity=10_000)  # the digests come back from the journal
    with pytest.raises(BatchConflict):
        again.insert(real[1])
    again.close()


def _reordered_batch(batch: TransitionBatch) -> TransitionBatch:
    return decode(_reordered(encode(batch)), TransitionBatch)
