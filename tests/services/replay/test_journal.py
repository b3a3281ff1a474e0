"""The journal: records survive reopening, torn tails are cut, corruption before the tail is an error."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.replay.journal import Journal, JournalError


def _records(journal: Journal) -> list[tuple[int, bytes]]:
    return list(journal.records())


def test_appended_records_survive_reopening(tmp_path: Path) -> None:
    journal = Journal(tmp_path, segment_bytes=90)
    assert journal.append([b"a" * 40, b"b" * 40]) == 0
    assert journal.append([b"c" * 40]) == 2  # rolls into a second segment
    journal.close()
    again = Journal(tmp_path, segment_bytes=90)
    assert _records(again) == [(0, b"a" * 40), (1, b"b" * 40), (2, b"c" * 40)]
    assert len(again) == 3 and again.next == 3 and again.truncated_bytes == 0
    assert len(list(tmp_path.glob("*.seg"))) == 2


@pytest.mark.parametrize("cut", [1, 5, 9, 20])
def test_a_torn_tail_is_cut_and_appending_goes_on(tmp_path: Path, cut: int) -> None:
    journal = Journal(tmp_path)
    journal.append([b"kept", b"x" * 30])
    journal.close()
    (segment,) = tmp_path.glob("*.seg")
    data = segment.read_bytes()
    segment.write_bytes(data[:-cut])  # a crash in the middle of writing the last record
    again = Journal(tmp_path)
    assert _records(again) == [(0, b"kept")] and again.truncated_bytes == len(data) - cut - 12
    again.append([b"next"])
    assert _records(Journal(tmp_path)) == [(0, b"kept"), (1, b"next")]


def test_a_flipped_bit_in_the_last_record_is_a_torn_tail(tmp_path: Path) -> None:
    journal = Journal(tmp_path)
    journal.append([b"one", b"two"])
    journal.close()
    (segment,) = tmp_path.glob("*.seg")
    data = bytearray(segment.read_bytes())
    data[-1] ^= 1
    segment.write_bytes(bytes(data))
    assert _records(Journal(tmp_path)) == [(0, b"one")]


def test_corruption_before_the_tail_is_an_error(tmp_path: Path) -> None:
    journal = Journal(tmp_path, segment_bytes=10)
    journal.append([b"first record"])
    journal.append([b"second record"])
    journal.close()
    first = sorted(tmp_path.glob("*.seg"))[0]
    data = bytearray(first.read_bytes())
    data[9] ^= 0xFF
    first.write_bytes(bytes(data))
    with pytest.raises(JournalError, match="CRC mismatch at byte 0, before the journal's tail"):
        Journal(tmp_path)


def test_a_missing_segment_is_an_error(tmp_path: Path) -> None:
    journal = Journal(tmp_path, segment_bytes=10)
    for i in range(3):
        journal.append([bytes([i]) * 20])
    journal.close()
    sorted(tmp_path.glob("*.seg"))[1].unlink()
    with pytest.raises(JournalError, match="a segment is missing"):
        Journal(tmp_path)
    (tmp_path / "junk.seg").write_bytes(b"")
    with pytest.raises(JournalError, match="not a journal segment name"):
        Journal(tmp_path)


def test_drop_before_deletes_whole_old_segments_only(tmp_path: Path) -> None:
    journal = Journal(tmp_path, segment_bytes=20)
    for i in range(6):
        journal.append([bytes([i]) * 20])  # one record per segment
    journal.drop_before(3)
    assert journal.first == 3 and [n for n, _ in journal.records()] == [3, 4, 5]
    journal.drop_before(100)  # never the current segment
    assert [n for n, _ in journal.records()] == [5]
    journal.close()
    assert [n for n, _ in Journal(tmp_path).records()] == [5]


def test_oversized_records_are_refused(tmp_path: Path) -> None:
    journal = Journal(tmp_path)
    with pytest.raises(ValueError, match="limited"):
        journal.append([bytes(257 << 20)])
    assert len(journal) == 0


def test_records_are_located_by_segment_file_and_byte_offset(tmp_path: Path) -> None:
    journal = Journal(tmp_path, segment_bytes=90)
    journal.append([b"a" * 40, b"b" * 40])
    journal.append([b"c" * 40])  # the second segment
    found = list(journal.located())
    first, second = f"{0:020d}.seg", f"{2:020d}.seg"
    assert [(r.number, r.segment.name, r.offset) for r in found] == [
        (0, first, 0),
        (1, first, 48),
        (2, second, 0),
    ]
    for record in found:
        frame = record.segment.read_bytes()[record.offset :]
        assert frame[8 : 8 + len(record.payload)] == record.payload
    assert [(r.number, r.payload) for r in found] == _records(journal)
