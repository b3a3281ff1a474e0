"""The 24 axis-aligned rotations and small rigid-transform helpers shared by bricks, scene and expert."""

from __future__ import annotations

import itertools

import numpy as np


def rot_x(quarter_turns: int) -> np.ndarray:
    """3x3 rotation by quarter_turns * 90 degrees about +X, exact in integers."""
    c, s = _cos_sin(quarter_turns)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], dtype=np.float64)


def rot_y(quarter_turns: int) -> np.ndarray:
    """3x3 rotation by quarter_turns * 90 degrees about +Y, exact in integers."""
    c, s = _cos_sin(quarter_turns)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], dtype=np.float64)


def rot_z(quarter_turns: int) -> np.ndarray:
    """3x3 rotation by quarter_turns * 90 degrees about +Z, exact in integers."""
    c, s = _cos_sin(quarter_turns)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def _cos_sin(quarter_turns: int) -> tuple[int, int]:
    return ((1, 0), (0, 1), (-1, 0), (0, -1))[quarter_turns % 4]


def _orthogonal_rotations() -> np.ndarray:
    """All 24 proper rotations mapping coordinate axes onto coordinate axes, identity first."""
    found: list[np.ndarray] = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            r = np.zeros((3, 3))
            for row, (col, sign) in enumerate(zip(perm, signs, strict=True)):
                r[row, col] = sign
            if np.linalg.det(r) > 0:
                found.append(r)
    found.sort(key=lambda r: (not np.array_equal(r, np.eye(3)), tuple(r.ravel())))
    return np.stack(found)


ORTHOGONAL_ROTATIONS: np.ndarray = _orthogonal_rotations()
"""(24, 3, 3) float64: index 0 is the identity; the order is fixed and is part of the action space."""


def transform(rotation: np.ndarray | None = None, translation: np.ndarray | None = None) -> np.ndarray:
    """4x4 rigid transform from a 3x3 rotation and a 3-vector (defaults: identity, zero)."""
    t = np.eye(4)
    if rotation is not None:
        t[:3, :3] = rotation
    if translation is not None:
        t[:3, 3] = translation
    return t


def inverse_rigid(t: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform without a general matrix inverse (exact for lattice poses)."""
    inv = np.eye(4)
    r = t[:3, :3].T
    inv[:3, :3] = r
    inv[:3, 3] = -r @ t[:3, 3]
    return inv


def rotation_index(rotation: np.ndarray, atol: float = 1e-6) -> int:
    """Index in ORTHOGONAL_ROTATIONS of an axis-aligned rotation; ValueError if it is not one."""
    rotation = np.asarray(rotation, dtype=np.float64)
    if rotation.shape != (3, 3) or not np.isfinite(rotation).all():
        # Without this, a NaN matrix passed as the identity (argmin of NaNs is 0, and NaN > atol is False).
        raise ValueError(f"rotation is not axis-aligned: need a finite 3x3 matrix, got {rotation.tolist()}")
    diff = np.abs(ORTHOGONAL_ROTATIONS - rotation[None]).reshape(24, -1).max(axis=1)
    best = int(np.argmin(diff))
    if diff[best] > atol:
        raise ValueError(f"rotation is not axis-aligned:\n{np.round(rotation, 4)}")
    return best


def rotation_angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle in radians of the relative rotation between two 3x3 rotations."""
    cos = (np.trace(a.T @ b) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))
