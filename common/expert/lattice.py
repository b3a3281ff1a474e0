"""Lattice moves: which offsets the translate action reaches, and the fewest translations covering one."""

from __future__ import annotations

import functools
from collections import deque
from collections.abc import Iterator

import numpy as np

from common.env.spaces import NUM_TRANSLATIONS, translation
from common.scene import edits
from common.scene.scene import WORLD_LIMIT

LATTICE = 4.0
"""LDU: sums of the translate offsets (8, 20, 24, 48, 80 LDU) reach exactly the multiples of 4 on an axis."""


def lattice_units(delta: np.ndarray) -> np.ndarray | None:
    """A vector in LATTICE units (int), or None when some component is off the lattice."""
    units = np.round(np.asarray(delta, dtype=np.float64) / LATTICE)
    if np.abs(units * LATTICE - delta).max() > 0.5:
        return None
    return units.astype(np.int64)


@functools.lru_cache(maxsize=1)
def _move_table() -> tuple[int, np.ndarray]:
    """(K, counts): counts[k + K] is the fewest signed translate offsets summing to k lattice units."""
    bound = int(2 * WORLD_LIMIT / LATTICE) + 64
    steps = [int(round(d / LATTICE)) for d in edits.TRANSLATE_DISTANCES]
    steps += [-d for d in steps]
    counts = np.full(2 * bound + 1, -1, dtype=np.int64)
    counts[bound] = 0
    queue = deque([0])
    while queue:
        here = queue.popleft()
        for step in steps:
            there = here + step
            if -bound <= there <= bound and counts[there + bound] < 0:
                counts[there + bound] = counts[here + bound] + 1
                queue.append(there)
    return bound, counts


def fewest_moves(delta: np.ndarray) -> int | None:
    """Fewest translate actions covering delta (LDU, camera-aligned frame); None off the lattice."""
    units = lattice_units(delta)
    if units is None:
        return None
    bound, counts = _move_table()
    if np.abs(units).max() > bound:
        return None
    return int(counts[units + bound].sum())


def useful_translations(delta: np.ndarray, budget: int) -> Iterator[tuple[int, int, float, np.ndarray]]:
    """Translations worth trying: those after which the rest can still be covered in budget - 1 moves.

    Yields (index, axis, signed distance, rest), with delta and rest in LDU, camera-aligned frame.
    """
    for index in range(NUM_TRANSLATIONS):
        axis, distance = translation(index)
        rest = np.asarray(delta, dtype=np.float64).copy()
        rest[axis] -= distance
        left = fewest_moves(rest)
        if left is not None and left <= budget - 1:
            yield index, axis, distance, rest
