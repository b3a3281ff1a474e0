"""The replay core: acks after the journal, duplicates stored once, restarts restore everything acked."""

from __future__ import annotations

import logging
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
from services.replay import core as core_module
from services.replay.core import BadBatch, BatchConflict, Quarantine, ReplayCore, SeenBatches
from services.replay.limiter import RateLimitTimeout, SamplesPerInsert
from tests.fakes import FakeRenderer
from tests.helpers import SPOILS, spoiled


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
    with pytest.raises(BatchConflict, match="'actor-a'/1 is stored with other content"):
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


@pytest.mark.parametrize("kind", list(SPOILS))
def test_a_batch_with_one_bad_row_is_refused_whole_and_never_journaled(
    tmp_path: Path, steps: list[Step], kind: str
) -> None:
    core = ReplayCore(tmp_path, capacity=10_000)
    first, second = _batches(steps)[:2]
    core.insert(first)
    bad, row = spoiled(second, kind)
    with pytest.raises(BadBatch, match=rf"^batch 'actor-a'/1, field {SPOILS[kind]}: row {row}\b") as refused:
        core.insert(bad)
    assert (refused.value.row, refused.value.field) == (row, SPOILS[kind])
    assert len(core.store) == len(first.transitions) and len(core.journal) == 1 and core.refused == 1
    assert not core.insert(second).duplicate  # the bad batch left no trace under its (actor, seq)
    core.close()
    assert len(ReplayCore(tmp_path, capacity=10_000).store) == len(first.transitions + second.transitions)


def _journal_with_bad_records(
    tmp_path: Path, steps: list[Step]
) -> tuple[list[TransitionBatch], bytes, bytes]:
    """Batches 0 and 2 journaled by the core, and between them two records written by hand.

    One does not decode; the other is batch 1 with a colour outside every palette, which decodes but
    fails the check.
    """
    batches = _batches(steps)[:3]
    core = ReplayCore(tmp_path, capacity=10_000)
    core.insert(batches[0])
    garbage, unchecked = b"\x93not a batch", encode(spoiled(batches[1], "label")[0])
    core.journal.append([garbage])
    core.journal.append([unchecked])
    core.insert(batches[2])
    core.close()
    return batches, garbage, unchecked


def test_a_bad_journal_record_is_quarantined_on_open_and_the_rest_restored(
    tmp_path: Path, steps: list[Step], caplog: pytest.LogCaptureFixture
) -> None:
    batches, garbage, unchecked = _journal_with_bad_records(tmp_path, steps)
    with caplog.at_level(logging.WARNING, logger="services.replay.core"):
        core = ReplayCore(tmp_path, capacity=10_000)
    assert core.quarantined == 2 and len(core.store) == len(batches[0].transitions + batches[2].transitions)
    segment = next((tmp_path / "journal").glob("*.seg"))
    where = {r.payload: r for r in core.journal.located()}
    lines = [r.getMessage() for r in caplog.records if "quarantined" in r.getMessage()]
    assert len(lines) == 2
    for line, payload, why in zip(
        lines, (garbage, unchecked), ("not_msgpack", "row 4: color 64"), strict=True
    ):
        record = where[payload]
        assert f"record {record.number} ({segment.name}, byte {record.offset}," in line and why in line, line
        copy = tmp_path / "quarantine" / f"{segment.stem}-{record.offset}.bin"
        assert copy.read_bytes() == payload and f"copied to {copy}" in line
    # Batch 1 was acknowledged when it was journaled, and the seqs on either side fold the watermark
    # over it: a resend is acknowledged as a duplicate, as before the restart.
    assert core.insert(batches[1]).duplicate
    core.close()
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="services.replay.core"):
        again = ReplayCore(tmp_path, capacity=10_000)  # the journal still holds them: not copied twice
    assert again.quarantined == 2 and len(list((tmp_path / "quarantine").iterdir())) == 2
    assert "already in" in caplog.text and len(again.store) == 2 * 8
    again.close()


def test_the_quarantine_is_bounded_in_files_bytes_and_log_lines(
    tmp_path: Path, steps: list[Step], caplog: pytest.LogCaptureFixture, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(core_module, "QUARANTINE_LOG", 3)
    core = ReplayCore(tmp_path, capacity=10_000)
    core.insert(_batches(steps)[0])
    core.journal.append([bytes([i]) * 10 for i in range(5)] + [b"x" * 100])
    core.close()
    with caplog.at_level(logging.WARNING, logger="services.replay.core"):
        core = ReplayCore(tmp_path, capacity=10_000, quarantine=Quarantine(tmp_path / "q", 4, 35))
    assert core.quarantined == 6 and len(core.store) == 8
    assert sorted(p.stat().st_size for p in (tmp_path / "q").iterdir()) == [10, 10, 10]  # 35 bytes at most
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 4 and "copied to" in lines[2]
    assert "quarantined 6 journal records in all (3 not logged one by one)" in lines[3]
    assert "holds 3 files, 30 bytes" in lines[3]
    core.close()
    fresh = Quarantine(tmp_path / "q", 4, 1 << 20)  # what is already there counts: one file more at most
    ReplayCore(tmp_path, capacity=10_000, quarantine=fresh).close()
    assert (fresh.files, fresh.bytes) == (4, 40)
    (tmp_path / "not-a-folder").write_bytes(b"")
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="services.replay.core"):  # a copy that fails is logged
        unusable = ReplayCore(tmp_path, capacity=10_000, quarantine=Quarantine(tmp_path / "not-a-folder"))
    assert unusable.quarantined == 6 and len(unusable.store) == 8 and "not copied: [Errno" in caplog.text
    unusable.close()
