"""Images on the wire: one zstd frame of raw (H, W, 3) uint8 bytes each, and instruction-image digests."""

from __future__ import annotations

import hashlib
import math
import threading
from collections.abc import Sequence

import numpy as np
import zstandard

from common.wire.messages import DIGEST_BYTES

ZSTD_LEVEL = 1
"""Fast and enough: a flat-shaded 128x128 view shrinks from 48 KiB to a few KiB (the replay's level)."""

MAGIC = b"\x28\xb5\x2f\xfd"
"""A zstd frame's first four bytes (RFC 8878)."""

BLOCK_MAX = 128 << 10
"""The most bytes one zstd block holds or regenerates (RFC 8878's Block_Maximum_Size)."""

_local = threading.local()  # zstd contexts are not thread-safe; one pair per thread


def _zstd() -> tuple[zstandard.ZstdCompressor, zstandard.ZstdDecompressor]:
    if not hasattr(_local, "pair"):
        _local.pair = (zstandard.ZstdCompressor(level=ZSTD_LEVEL), zstandard.ZstdDecompressor())
    pair: tuple[zstandard.ZstdCompressor, zstandard.ZstdDecompressor] = _local.pair
    return pair


def instruction_digest(image: np.ndarray) -> bytes:
    """blake2b-128 of an instruction image's bytes, or b"" for the empty stack's all-zero image."""
    raw = np.ascontiguousarray(image, dtype=np.uint8)
    return b"" if not raw.any() else hashlib.blake2b(raw.tobytes(), digest_size=DIGEST_BYTES).digest()


def compress_image(image: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 image as one zstd frame of its raw row-major bytes."""
    return _zstd()[0].compress(np.ascontiguousarray(image, dtype=np.uint8).tobytes())


def decompress_image(data: bytes, shape: Sequence[int]) -> np.ndarray:
    """The (read-only) image `compress_image` made `data` from.

    The frame's header is read before anything is allocated: a frame that claims another size than
    `shape` needs is refused, whatever it claims.

    Raises:
        ValueError: `data` is not a zstd frame of exactly that many bytes.
    """
    size = int(np.prod(shape))
    try:
        claimed = zstandard.frame_content_size(data)
        if claimed not in (size, -1):  # -1: the header does not say (a streamed frame)
            raise ValueError(f"an image frame claims {claimed} bytes, {tuple(shape)} needs {size}")
        raw = _zstd()[1].decompress(data, max_output_size=size)
    except zstandard.ZstdError as exc:
        raise ValueError(f"an image is not a zstd frame: {exc}") from None
    if len(raw) != size:
        raise ValueError(f"an image decompressed to {len(raw)} bytes, {tuple(shape)} needs {size}")
    return np.frombuffer(raw, np.uint8).reshape(tuple(shape))


def check_image_frame(data: bytes, shape: Sequence[int]) -> None:
    """Refuse, decompressing nothing, bytes that cannot be one zstd frame of exactly an image of `shape`.

    The frame's header must state its content size (`compress_image` always does), and that size must
    be the image's; then the block headers are walked (a few bytes each, one block per 128 KiB): they
    must end exactly where `data` ends, nothing cut off and nothing after, and be able to regenerate
    that size. What it cannot see is whether the compressed blocks themselves decode: only
    `decompress_image` proves that.

    Raises:
        ValueError: saying what is wrong.
    """
    size = math.prod(shape)
    if data[:4] != MAGIC:
        raise ValueError("an image is not a zstd frame (no zstd magic number)")
    try:
        claimed = zstandard.frame_content_size(data)
        offset = zstandard.frame_header_size(data)
    except zstandard.ZstdError as exc:
        raise ValueError(f"an image is not a zstd frame: {exc}") from None
    if claimed == -1:
        raise ValueError(f"an image frame does not state its size, {tuple(shape)} needs {size}")
    if claimed != size:
        raise ValueError(f"an image frame claims {claimed} bytes, {tuple(shape)} needs {size}")
    least = most = blocks = 0  # bytes the blocks regenerate, at least and at most
    last = False
    while not last:
        blocks += 1
        if blocks > 1 + size // 1024:  # bounds the walk: 1 KiB a block on average is already absurd
            raise ValueError(f"an image frame of {blocks}+ blocks for {size} bytes")
        if offset + 3 > len(data):
            raise ValueError("an image frame is cut short")
        header = int.from_bytes(data[offset : offset + 3], "little")
        last, kind, length = bool(header & 1), (header >> 1) & 3, header >> 3
        if kind == 3 or length > BLOCK_MAX:
            raise ValueError(f"an image frame's block {blocks} has a bad header")
        offset += 3 + (1 if kind == 1 else length)  # an RLE block (1) holds one byte; raw (0), compressed (2)
        if kind == 2:
            most += BLOCK_MAX
        else:
            least, most = least + length, most + length
    offset += 4 if data[4] & 4 else 0  # the content checksum, when the frame descriptor says there is one
    if offset != len(data):
        raise ValueError(f"an image frame {'is cut short' if offset > len(data) else 'has bytes after it'}")
    if not least <= size <= most:
        raise ValueError(f"an image frame's blocks cannot regenerate the {size} bytes it claims")
