"""Images on the wire: one zstd frame of raw (H, W, 3) uint8 bytes each, and instruction-image digests."""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Sequence

import numpy as np
import zstandard

from common.wire.messages import DIGEST_BYTES

ZSTD_LEVEL = 1
"""Fast and enough: a flat-shaded 128x128 view shrinks from 48 KiB to a few KiB (the replay's level)."""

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
