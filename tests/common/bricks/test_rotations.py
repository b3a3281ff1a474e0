from __future__ import annotations

import itertools

import numpy as np
import pytest

from common.bricks.rotations import (
    ORTHOGONAL_ROTATIONS,
    inverse_rigid,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle,
    rotation_index,
    transform,
)


def test_24_distinct_proper_axis_aligned_rotations_identity_first() -> None:
    assert ORTHOGONAL_ROTATIONS.shape == (24, 3, 3)
    assert np.array_equal(ORTHOGONAL_ROTATIONS[0], np.eye(3))
    assert len({tuple(r.ravel()) for r in ORTHOGONAL_ROTATIONS}) == 24
    for r in ORTHOGONAL_ROTATIONS:
        assert np.array_equal(r @ r.T, np.eye(3))
        assert np.isclose(np.linalg.det(r), 1.0)
        assert set(np.unique(r).tolist()) <= {-1.0, 0.0, 1.0}


def test_rotations_form_a_group() -> None:
    keys = {tuple(r.ravel()) for r in ORTHOGONAL_ROTATIONS}
    for a, b in itertools.product(ORTHOGONAL_ROTATIONS, repeat=2):
        assert tuple((a @ b).ravel()) in keys


def test_order_is_fixed() -> None:
    # The index is part of the action space: pin a few entries.
    assert np.array_equal(ORTHOGONAL_ROTATIONS[4], rot_y(2))
    assert np.array_equal(ORTHOGONAL_ROTATIONS[11], rot_y(3))
    assert np.array_equal(ORTHOGONAL_ROTATIONS[15], rot_y(1))


@pytest.mark.parametrize("rot", [rot_x, rot_y, rot_z])
def test_quarter_turns_are_exact_and_periodic(rot: object) -> None:
    assert callable(rot)
    assert np.array_equal(rot(0), np.eye(3))
    assert np.array_equal(rot(4), np.eye(3))
    assert np.array_equal(rot(-1), rot(3))
    assert np.array_equal(rot(1) @ rot(1), rot(2))
    assert np.array_equal(rot(1) @ rot(3), np.eye(3))
    assert np.isclose(rotation_angle(np.eye(3), rot(1)), np.pi / 2)


def test_right_handed_quarter_turns() -> None:
    x, y, z = np.eye(3)
    assert np.array_equal(rot_x(1) @ y, z)
    assert np.array_equal(rot_y(1) @ z, x)
    assert np.array_equal(rot_z(1) @ x, y)


def test_transform_and_inverse_rigid() -> None:
    assert np.array_equal(transform(), np.eye(4))
    t = transform(rot_x(1) @ rot_y(3), np.array([20.0, -24.0, 8.0]))
    assert np.array_equal(t[:3, :3], rot_x(1) @ rot_y(3))
    assert np.array_equal(t[:3, 3], [20.0, -24.0, 8.0])
    assert np.array_equal(t[3], [0, 0, 0, 1])
    inv = inverse_rigid(t)
    assert np.array_equal(inv @ t, np.eye(4))  # exact for lattice poses
    assert np.array_equal(t @ inv, np.eye(4))
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    g = transform(q, rng.normal(size=3) * 100)
    assert np.allclose(inverse_rigid(g), np.linalg.inv(g))


def test_rotation_index_round_trips_every_rotation() -> None:
    for i, r in enumerate(ORTHOGONAL_ROTATIONS):
        assert rotation_index(r) == i
        assert rotation_index(r + 1e-9) == i


@pytest.mark.parametrize(
    "bad",
    [
        np.diag([-1.0, 1.0, 1.0]),  # a reflection
        np.zeros((3, 3)),
        rot_y(1) * 0.5,
        np.array([[np.cos(0.3), 0, np.sin(0.3)], [0, 1, 0], [-np.sin(0.3), 0, np.cos(0.3)]]),
        np.full((3, 3), np.nan),
        np.where(np.eye(3) > 0, np.nan, 0.0),
        np.eye(4),
        np.eye(2),
        np.float64(1.0),
    ],
)
def test_rotation_index_rejects_non_axis_aligned(bad: np.ndarray) -> None:
    with pytest.raises(ValueError, match="axis-aligned"):
        rotation_index(bad)


def test_rotation_angle() -> None:
    assert rotation_angle(np.eye(3), np.eye(3)) == pytest.approx(0.0, abs=1e-7)
    assert rotation_angle(np.eye(3), rot_z(2)) == pytest.approx(np.pi)
    assert rotation_angle(rot_x(1), rot_x(1) @ rot_y(1)) == pytest.approx(np.pi / 2)
    # Slightly non-orthonormal input (trace just above 3) must not produce NaN.
    assert rotation_angle(np.eye(3), np.eye(3) * (1 + 1e-12)) == pytest.approx(0.0, abs=1e-5)
