"""Convex hulls of small point sets straight from qhull, triangles wound outward (fcl's Convex input)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull


def convex_hull(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The hull's vertices (k, 3) and triangles (m, 3) indexing them, wound outward (counter-clockwise).

    The same vertices as trimesh.convex.convex_hull (same qhull options, "QbB Pp Qt"), without building
    a mesh: collision sweeps ask for thousands of hulls of 16 or so points, and trimesh spends about
    five times as long on each (`bench.collision`: `swept_hull_ms` against `trimesh_swept_hull_ms`).

    Raises:
        scipy.spatial.QhullError: the points span no volume (fewer than 4, or all on a plane).
    """
    points = np.asarray(points, dtype=np.float64)
    hull = ConvexHull(points, qhull_options="QbB Pp Qt")
    triangles = hull.simplices.copy()
    a, b, c = (points[triangles[:, i]] for i in range(3))
    inward = np.einsum("ij,ij->i", np.cross(b - a, c - a), hull.equations[:, :3]) < 0
    triangles[inward] = triangles[inward][:, ::-1]
    used, faces = np.unique(triangles, return_inverse=True)
    return points[used], faces.reshape(-1, 3)
