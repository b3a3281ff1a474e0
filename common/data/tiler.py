"""Greedy largest-part tiler (LTRON's ``brick_fill``): cover a box of lattice cells with plates or bricks.

A layer is a box ``x1 <= i < x2`` (studs along X), ``k1 <= k < k2`` (plates along Y) and ``z1 <= j < z2``
(studs along Z); a part covering cells ``[i, i + w) x [j, j + l)`` of a layer with top ``k2`` sits at
``x = (i + w / 2) * 20``, ``y = k2 * 8``, ``z = (j + l / 2) * 20`` (the catalog origin is the centre of
the part's top face). Starting from the free cell with the smallest (x, z), the tiler takes the largest
part that fits the free cells, places it and repeats. The layout step is pure (`greedy_layout`), so it
is tested without a scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_y, transform
from common.bricks.shape import PLATE_HEIGHT, STUD_PITCH, BrickShape

FILL_PARTS: dict[int, tuple[str, ...]] = {
    1: (
        "plate_1x1",
        "plate_1x2",
        "plate_1x4",
        "plate_1x6",
        "plate_1x8",
        "plate_1x10",
        "plate_1x12",
        "plate_2x2",
        "plate_2x3",
        "plate_2x4",
        "plate_2x6",
        "plate_2x8",
        "plate_2x10",
        "plate_2x12",
        "plate_2x16",
        "plate_4x4",
        "plate_4x6",
        "plate_4x8",
        "plate_4x12",
    ),
    3: (
        "brick_1x1",
        "brick_1x2",
        "brick_1x4",
        "brick_1x6",
        "brick_1x8",
        "brick_1x10",
        "brick_1x12",
        "brick_2x2",
        "brick_2x3",
        "brick_2x4",
        "brick_2x6",
        "brick_2x8",
        "brick_2x10",
    ),
}
"""Parts the tiler may use, by layer height in plates: LTRON's brick_fill sizes (no 2x16 brick exists)."""


@dataclass(frozen=True)
class Placement:
    """One tiled part: cells [i, i + w) x [j, j + l) of the layer (indices relative to the layer box)."""

    i: int
    j: int
    w: int
    l: int  # noqa: E741 (LTRON's name for the length along Z)


def _footprints(height: int) -> list[tuple[int, int]]:
    """(w, l) footprints in both orientations, largest area first; ties prefer the long side along Z."""
    out = set()
    for name in FILL_PARTS[height]:
        small, large = (int(v) for v in name.rsplit("_", 1)[1].split("x"))
        out.add((small, large))
        out.add((large, small))
    return sorted(out, key=lambda wl: (-wl[0] * wl[1], wl[0] > wl[1], wl))


def greedy_layout(free: np.ndarray, height: int) -> list[Placement]:
    """Cover every True cell of `free` (shape (W, L)) with the largest parts that fit, LTRON-style.

    Args:
        free: (W, L) bool, True where the layer still needs a part.
        height: layer height in plates, a key of FILL_PARTS (1 = plates, 3 = bricks).

    Returns:
        The placements in order; every True cell is covered exactly once.
    """
    free = np.array(free, dtype=bool)
    sizes = _footprints(height)
    out: list[Placement] = []
    while free.any():
        xs, zs = np.nonzero(free)
        i = int(xs.min())
        j = int(zs[xs == i].min())
        for w, l in sizes:  # noqa: E741
            if i + w <= free.shape[0] and j + l <= free.shape[1] and free[i : i + w, j : j + l].all():
                break
        else:  # pragma: no cover - the 1x1 always fits
            raise AssertionError("no part fits a free cell")
        free[i : i + w, j : j + l] = False
        out.append(Placement(i, j, w, l))
    return out


def part_for(w: int, l: int, height: int) -> tuple[BrickShape, np.ndarray]:  # noqa: E741
    """The fill part covering w (X) by l (Z) cells in a layer of `height` plates, and its rotation."""
    small, large = sorted((w, l))
    kind = "plate" if height == 1 else "brick"
    shape = shape_by_name(f"{kind}_{small}x{large}")
    nx = round(float(shape.bbox[1, 0] - shape.bbox[0, 0]) / STUD_PITCH)
    return shape, (np.eye(3) if nx == w else rot_y(1))


def placement_pose(x1: int, k2: int, z1: int, p: Placement, rotation: np.ndarray) -> np.ndarray:
    """World pose of a placement in a layer whose box starts at cell (x1, z1) and whose top is k2."""
    centre = np.array(
        [(x1 + p.i + p.w / 2) * STUD_PITCH, k2 * PLATE_HEIGHT, (z1 + p.j + p.l / 2) * STUD_PITCH]
    )
    return transform(rotation, centre)


def layer_steps(height: int) -> Sequence[int]:
    """Split a stack of `height` plates into brick layers (3) first, then plate layers (1)."""
    return [3] * (height // 3) + [1] * (height % 3)
