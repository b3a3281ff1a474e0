"""Whole-file MCAP checksums: the data-section CRC the Python writer leaves 0, and the summary CRC.

MCAP covers its chunks with CRCs, but the Python `mcap` writer leaves the DataEnd record's
`data_section_crc` at 0 ("not available"), so a flipped byte in the Header or any record outside a
chunk went unnoticed, and its readers never check the footer's `summary_crc`. `seal` writes the data
section's CRC into a finished file (CRC-32 of every byte before the DataEnd record, the leading magic
included, as `mcap`'s own stream reader computes it); `verify` checks every CRC of a file.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

from mcap.stream_reader import StreamReader

MAGIC = b"\x89MCAP0\r\n"
_FOOTER = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END = 1 + 8 + 4  # opcode, length, data_section_crc
DATA_END_OPCODE = 0x0F
FOOTER_OPCODE = 0x02


class McapCrcError(ValueError):
    """A CRC of the file does not match its bytes, or its end records are not where MCAP puts them."""


def _layout(data: bytes) -> tuple[int, int, int, int]:
    """(data_end offset, summary_start, footer offset, summary_crc) of a whole MCAP file's bytes."""
    footer = len(data) - len(MAGIC) - _FOOTER
    if footer < len(MAGIC) or data[footer] != FOOTER_OPCODE or data[-len(MAGIC) :] != MAGIC:
        raise McapCrcError("no MCAP footer at the end of the file")
    summary_start, _, summary_crc = struct.unpack_from("<QQI", data, footer + 9)
    data_end = (summary_start or footer) - _DATA_END
    if not len(MAGIC) <= data_end < footer or data[data_end] != DATA_END_OPCODE:
        raise McapCrcError(f"no DataEnd record before the summary (summary start {summary_start})")
    return data_end, summary_start, footer, summary_crc


def seal(path: str | Path) -> None:
    """Write the data section's CRC into the DataEnd record of a finished MCAP file, in place."""
    data = Path(path).read_bytes()
    data_end, _, _, _ = _layout(data)
    with open(path, "r+b") as handle:
        handle.seek(data_end + 9)
        handle.write(struct.pack("<I", zlib.crc32(data[:data_end])))


def verify(path: str | Path) -> None:
    """Check the summary CRC, the data-section CRC (where written) and every chunk's CRC.

    Raises:
        McapCrcError: the summary CRC does not match, or the end records are not where they must be.
        ValueError: (mcap's CRCValidationError) the data section or a chunk does not match its CRC;
            or whatever the mcap stream reader raises on the damage it meets first.
    """
    data = Path(path).read_bytes()
    _, summary_start, footer, summary_crc = _layout(data)
    if summary_start and summary_crc and zlib.crc32(data[summary_start : footer + 9 + 16]) != summary_crc:
        raise McapCrcError("the summary section does not match its CRC")
    with open(path, "rb") as handle:
        for _ in StreamReader(handle, validate_crcs=True).records:
            pass
