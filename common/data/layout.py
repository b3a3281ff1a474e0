"""The on-disk dataset layout shared by the writer and the reader: format version, names, digests."""

from __future__ import annotations

import hashlib
from pathlib import Path

FORMAT_VERSION = 1
"""Version of the dataset JSON and shard layout; readers reject any other."""

_HASH_BLOCK = 1 << 20


def member_name(name: str, split: str, index: int) -> str:
    """The tar member name of a scene: ``<name>_<split>_<index:08d>.mpd``."""
    return f"{name}_{split}_{index:08d}.mpd"


def shard_path(name: str, split: str, shard_index: int) -> str:
    """A shard's path relative to the dataset JSON: ``<name>/<split>-NNNNNN.tar``."""
    return f"{name}/{split}-{shard_index:06d}.tar"


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_HASH_BLOCK):
            digest.update(block)
    return digest.hexdigest()
