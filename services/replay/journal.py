"""An append-only, crash-safe record log in segment files: what the replay acknowledges is on disk.

Each record is framed as ``length (u32) | crc32 (u32) | payload``. `append` writes a group of records
and fsyncs before returning, so a caller may acknowledge them. On open, every segment is scanned;
a torn tail (a crash in the middle of a write: a short frame or a CRC mismatch in the last segment)
is cut off, so what was acknowledged survives and nothing half-written is read back. Corruption
anywhere else is an error, not silently skipped. Segments roll at `segment_bytes`; `drop_before`
deletes whole segments once all their records are no longer needed (FIFO eviction).
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import BinaryIO, NamedTuple

from common.errors import InstructioNetError

_FRAME = struct.Struct("<II")
_SUFFIX = ".seg"
MAX_RECORD = 256 << 20
"""Largest record accepted (bytes): a bound against a corrupt length reading gigabytes."""


class JournalError(InstructioNetError, OSError):
    """A journal that cannot be read back: corruption before its tail, or an unusable folder."""


class Record(NamedTuple):
    """One journal record and where it lies."""

    number: int
    segment: Path
    """Its segment file."""
    offset: int
    """Byte offset of its frame (length, CRC) in the segment."""
    payload: bytes


class Journal:
    """Records numbered 0, 1, 2, ... across segment files `<first record number>.seg` in `folder`.

    Args:
        folder: where the segments live (created if missing).
        segment_bytes: roll to a new segment once the current one reaches this size.
        sync: fsync after each append (durability); tests of other parts may turn it off.
    """

    def __init__(self, folder: str | Path, segment_bytes: int = 64 << 20, sync: bool = True) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.segment_bytes = int(segment_bytes)
        self.sync = sync
        self._segments: list[tuple[int, int]] = []
        """(first record number, record count) per segment, oldest first."""
        self.truncated_bytes = 0
        """Bytes of a torn tail cut off at open (0 after a clean shutdown)."""
        self._scan()
        self._handle: BinaryIO | None = None

    # -- reading ---------------------------------------------------------------------------------

    def _paths(self) -> list[tuple[int, Path]]:
        found = []
        for path in self.folder.glob(f"*{_SUFFIX}"):
            try:
                found.append((int(path.stem), path))
            except ValueError:
                raise JournalError(f"{path}: not a journal segment name") from None
        return sorted(found)

    def _scan(self) -> None:
        paths = self._paths()
        expected = paths[0][0] if paths else 0
        for position, (first, path) in enumerate(paths):
            if first != expected:
                raise JournalError(
                    f"{path}: starts at record {first}, expected {expected} (a segment is missing)"
                )
            count, good = 0, 0
            for _, end in self._frames(path, last=position == len(paths) - 1):
                count, good = count + 1, end
            size = path.stat().st_size
            if good < size:  # a torn tail: only possible in the last segment (_frames raises otherwise)
                with open(path, "rb+") as handle:
                    handle.truncate(good)
                self.truncated_bytes += size - good
            self._segments.append((first, count))
            expected = first + count

    def _frames(self, path: Path, last: bool) -> Iterator[tuple[bytes, int]]:
        """(payload, end offset) of each whole, intact record of a segment."""
        data = path.read_bytes()
        offset = 0
        while offset < len(data):
            bad = None
            if offset + _FRAME.size > len(data):
                bad = "a short frame header"
            else:
                length, crc = _FRAME.unpack_from(data, offset)
                end = offset + _FRAME.size + length
                if length > MAX_RECORD:
                    bad = f"a record length of {length} bytes"
                elif end > len(data):
                    bad = "a short record"
                elif zlib.crc32(data[offset + _FRAME.size : end]) != crc:
                    bad = "a CRC mismatch"
            if bad is not None:
                if last:
                    return  # a torn tail: the caller cuts it off
                raise JournalError(f"{path}: {bad} at byte {offset}, before the journal's tail")
            yield data[offset + _FRAME.size : end], end
            offset = end

    def __len__(self) -> int:
        """Records held (after `drop_before`, those still in the journal)."""
        return sum(count for _, count in self._segments)

    @property
    def first(self) -> int:
        """Number of the oldest record held."""
        return self._segments[0][0] if self._segments else 0

    @property
    def next(self) -> int:
        """Number the next appended record gets."""
        if not self._segments:
            return 0
        first, count = self._segments[-1]
        return first + count

    def records(self) -> Iterator[tuple[int, bytes]]:
        """(record number, payload) of every record held, oldest first."""
        for record in self.located():
            yield record.number, record.payload

    def located(self) -> Iterator[Record]:
        """Every record held with where it lies (segment file, byte offset of its frame), oldest first."""
        for first, _ in self._segments:
            path = self.folder / f"{first:020d}{_SUFFIX}"
            for number, (payload, end) in enumerate(self._frames(path, last=False), start=first):
                yield Record(number, path, end - len(payload) - _FRAME.size, payload)

    # -- writing ---------------------------------------------------------------------------------

    def append(self, payloads: Sequence[bytes]) -> int:
        """Write records durably (fsync before returning); the number of the first one."""
        if any(len(p) > MAX_RECORD for p in payloads):
            raise ValueError(f"a journal record is limited to {MAX_RECORD} bytes")
        start = self.next
        if not self._segments or self._current_size() >= self.segment_bytes:
            self._roll(start)
        frame = b"".join(_FRAME.pack(len(p), zlib.crc32(p)) + p for p in payloads)
        handle = self._open_current()
        handle.write(frame)
        handle.flush()
        if self.sync:
            os.fsync(handle.fileno())
        first, count = self._segments[-1]
        self._segments[-1] = (first, count + len(payloads))
        return start

    def drop_before(self, number: int) -> None:
        """Delete every segment whose records all come before `number` (never the current one)."""
        while len(self._segments) > 1 and sum(self._segments[0]) <= number:
            first, _ = self._segments.pop(0)
            (self.folder / f"{first:020d}{_SUFFIX}").unlink()

    def close(self) -> None:
        """Close the open segment."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def _current_size(self) -> int:
        first, _ = self._segments[-1]
        path = self.folder / f"{first:020d}{_SUFFIX}"
        return path.stat().st_size if path.exists() else 0

    def _roll(self, start: int) -> None:
        self.close()
        self._segments.append((start, 0))
        (self.folder / f"{start:020d}{_SUFFIX}").touch()
        if self.sync:  # the new file's directory entry must survive a crash as well
            fd = os.open(self.folder, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)

    def _open_current(self) -> BinaryIO:
        if self._handle is None:
            first, _ = self._segments[-1]
            self._handle = open(self.folder / f"{first:020d}{_SUFFIX}", "ab")
        return self._handle
