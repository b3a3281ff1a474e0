"""convex_hull: trimesh's hull vertices, triangles wound outward, and no hull of a flat set."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial import QhullError

from common.bricks.catalog import all_shapes
from common.bricks.hull import convex_hull


def test_swept_catalog_elements_get_trimeshs_hull_wound_outward() -> None:
    rng = np.random.default_rng(0)
    elements = [e for shape in all_shapes() for e in shape.collision]
    for element in elements[:: max(1, len(elements) // 300)]:
        direction = rng.normal(size=3)
        points = np.concatenate([element.vertices, element.vertices + direction * rng.uniform(1, 20)])
        vertices, triangles = convex_hull(points)
        theirs = trimesh.convex.convex_hull(points)
        assert {tuple(v) for v in np.round(vertices, 6)} == {tuple(v) for v in np.round(theirs.vertices, 6)}
        mesh = trimesh.Trimesh(vertices, triangles, process=False)
        assert mesh.is_winding_consistent and mesh.is_watertight
        assert mesh.volume == pytest.approx(theirs.volume, rel=1e-9)  # positive: the faces point out


def test_points_on_a_plane_have_no_hull() -> None:
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0]], dtype=float)
    with pytest.raises(QhullError):
        convex_hull(flat)
