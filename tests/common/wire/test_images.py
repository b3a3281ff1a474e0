"""Images on the wire: zstd frames of raw bytes, refused before allocation when they claim another size."""

from __future__ import annotations

import re
import struct

import numpy as np
import pytest
import zstandard

from common.wire.images import check_image_frame, compress_image, decompress_image, instruction_digest


def test_an_image_round_trips_read_only() -> None:
    image = np.arange(4 * 4 * 3, dtype=np.uint8).reshape(4, 4, 3)
    out = decompress_image(compress_image(image), (4, 4, 3))
    assert np.array_equal(out, image) and not out.flags.writeable


def test_digests_name_content_and_the_empty_stack_has_none() -> None:
    image = np.zeros((4, 4, 3), np.uint8)
    assert instruction_digest(image) == b""
    image[1, 2, 0] = 9
    assert len(instruction_digest(image)) == 16 and instruction_digest(image) != instruction_digest(image * 2)


def test_junk_and_frames_of_another_size_are_refused() -> None:
    with pytest.raises(ValueError, match="not a zstd frame"):
        decompress_image(b"junk", (4, 4, 3))
    with pytest.raises(ValueError, match="claims 12 bytes, .* needs 48"):
        decompress_image(compress_image(np.zeros((2, 2, 3), np.uint8)), (4, 4, 3))


def test_a_frame_claiming_a_huge_size_is_refused_without_allocating_it() -> None:
    # A 1 MiB zero frame is a few dozen bytes; its header says 1 MiB, which is checked before decoding.
    huge = compress_image(np.zeros((1024, 1024, 1), np.uint8))
    assert len(huge) < 200
    with pytest.raises(ValueError, match="claims 1048576 bytes"):
        decompress_image(huge, (4, 4, 3))


def _frames() -> dict[str, tuple[bytes, tuple[int, ...]]]:
    rng = np.random.default_rng(0)
    flat = (rng.integers(0, 4, (128, 128, 3)) * 60).astype(np.uint8)
    large = rng.integers(0, 4, (400, 400, 3)).astype(np.uint8)  # 480,000 bytes: four blocks and more
    return {
        "flat": (compress_image(flat), flat.shape),
        "zeros (RLE blocks)": (compress_image(np.zeros((256, 256, 3), np.uint8)), (256, 256, 3)),
        "noise (raw blocks)": (
            compress_image(rng.integers(0, 256, (64, 64, 3)).astype(np.uint8)),
            (64, 64, 3),
        ),
        "with checksum": (zstandard.ZstdCompressor(write_checksum=True).compress(flat.tobytes()), flat.shape),
        "many blocks": (zstandard.ZstdCompressor(level=19).compress(large.tobytes()), large.shape),
    }


@pytest.mark.parametrize("name", list(_frames()))
def test_a_whole_frame_of_the_right_size_passes_the_header_check(name: str) -> None:
    frame, shape = _frames()[name]
    check_image_frame(frame, shape)
    assert decompress_image(frame, shape).shape == shape


def test_a_frame_is_refused_by_its_headers_without_decompressing() -> None:
    frame, shape = _frames()["flat"]
    streamed = zstandard.ZstdCompressor(write_content_size=False).compress(b"\x01" * 49152)
    skippable = struct.pack("<II", 0x184D2A50, 4) + b"abcd"
    bad_block = frame[:7] + bytes([0b111]) + frame[8:]  # block type 3 is reserved
    cases = {
        b"junk": "not a zstd frame",
        skippable: "not a zstd frame",
        frame[:6]: "not a zstd frame",
        compress_image(np.zeros((4, 4, 3), np.uint8)): "claims 48 bytes, (128, 128, 3) needs 49152",
        streamed: "does not state its size",
        frame[:7]: "cut short",
        frame[:-1]: "cut short",
        frame + b"\x00": "bytes after it",
        frame[:7] + bytes(200): "of 50+ blocks",  # a valid header, then too many empty raw blocks
        frame[:7] + bytes([1, 0, 0]): "cannot regenerate",  # ... or one last empty block
        bad_block: "bad header",
    }
    for data, message in cases.items():
        with pytest.raises(ValueError, match=re.escape(message)):
            check_image_frame(data, shape)
