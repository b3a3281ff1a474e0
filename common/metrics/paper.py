"""LTRON's own pose-match rules, reimplemented for `mode="paper"` so scores compare with published ones."""

from __future__ import annotations

import math
from functools import cache

import numpy as np

from common.bricks.catalog import shape_by_id
from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rot_x, rot_y, rot_z

POSITION_RADIUS = 0.01
"""LDU: LTRON first keeps only targets within this distance (its KD-tree ball query), then checks 1 LDU."""
ANGLE_TOLERANCE = 0.08
"""Radians, as in the default mode."""
_AXIS_EPSILON = 1e-6
"""Below this norm of the antisymmetric part LTRON gives up on the axis and uses +Y."""
_UP = np.array([0.0, 1.0, 0.0])


@cache
def symmetry_axes(class_id: int) -> tuple[tuple[np.ndarray, float], ...]:
    """The shape's symmetry set in LTRON's vocabulary: (axis, angle) for each of rx90/rx180/ry90/...

    LTRON's table names, per axis, a quarter turn ("ry90", which makes "ry180" redundant) or a half
    turn; here the names follow from the catalog's symmetry group about the part origin.
    """
    group = shape_by_id(class_id).symmetry_rotations
    out = []
    for axis, turn in ((np.eye(3)[0], rot_x), (_UP, rot_y), (np.eye(3)[2], rot_z)):
        for quarter_turns in (1, 2):
            if any(np.allclose(turn(quarter_turns)[:3, :3], r) for r in group):
                out.append((axis, quarter_turns * math.pi / 2))
                break
    return tuple(out)


def rotation_matches(class_id: int, relative: np.ndarray) -> bool:
    """LTRON's orientation test for a relative rotation r_a^T r_b of two poses of one shape.

    It accepts angles under the tolerance, and otherwise reads an axis from the antisymmetric part of
    the rotation; that part vanishes for every half turn, so the axis then defaults to +Y and any
    half turn (upside down, or about X or Z) counts as a "ry180" or "ry90" symmetry.
    """
    angle = math.acos(min(1.0, max(-1.0, (float(np.trace(relative)) - 1.0) / 2.0)))
    if angle < ANGLE_TOLERANCE:
        return True
    w = np.array(
        [relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0], relative[1, 0] - relative[0, 1]]
    )
    norm = float(np.linalg.norm(w))
    axis = w / norm if norm >= _AXIS_EPSILON else _UP
    cos_limit = math.cos(ANGLE_TOLERANCE)
    for sym_axis, step in symmetry_axes(class_id):
        if (
            abs(float(sym_axis @ axis)) > cos_limit
            and abs(round(angle / step) * step - angle) < ANGLE_TOLERANCE
        ):
            return True
    return False


def poses_match(class_id: int, a: np.ndarray, b: np.ndarray) -> bool:
    """LTRON's pose test: origins within the ball-query radius, orientations by `rotation_matches`."""
    if float(np.sum((a[:3, 3] - b[:3, 3]) ** 2)) > POSITION_RADIUS**2:
        return False
    return rotation_matches(class_id, a[:3, :3].T @ b[:3, :3])


@cache
def accepted_rotations(class_id: int) -> np.ndarray:
    """(K, 3, 3) axis-aligned relative rotations `rotation_matches` accepts, identity first.

    The paper mode votes with these, so a candidate's votes still bound its matches.
    """
    ok = [r for r in ORTHOGONAL_ROTATIONS if rotation_matches(class_id, r)]
    ok.sort(key=lambda r: -float(np.trace(r)))  # the identity (trace 3) first
    return np.stack(ok)
