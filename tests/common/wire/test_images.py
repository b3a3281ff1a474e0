"""Images on the wire: zstd frames of raw bytes, refused before allocation when they claim another size."""

from __future__ import annotations

import numpy as np
import pytest

from common.wire.images import compress_image, decompress_image, instruction_digest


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
