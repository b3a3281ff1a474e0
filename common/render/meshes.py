"""Render geometry without GL: per-shape triangle soups, baked Lambert lighting, a per-instance cache.

The colour pass draws the whole scene as one pyrender mesh with per-vertex colours and
``RenderFlags.FLAT`` (no lighting in the shader), so the lighting is baked here: every triangle gets its
LDraw colour times a brightness that depends only on its world normal. Triangles are unrolled (three
vertices each, none shared), so every face keeps its own flat colour.

`GeometryCache` keeps each instance's world-space triangles, colours and snap positions keyed by
(shape, colour, pose): after an edit only the instances that changed are transformed again, and the
merged arrays are a concatenation of cached pieces.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from common.bricks.colors import color as ldraw_color
from common.bricks.shape import STUD_RADIUS, BrickShape, Polarity

BACKGROUND_RGB: tuple[int, int, int] = (236, 236, 236)
"""Light neutral grey: no LDraw colour of the RC palettes, and brighter than any lit brick face."""

AMBIENT = 0.42
"""Brightness of a face that no light reaches (so no face is ever black)."""
KEY_LIGHT = (np.array([0.5, 1.0, -0.05]) / np.linalg.norm([0.5, 1.0, -0.05]), 0.55)
"""(direction toward the light, strength): from above, on the +X / -Z side the default camera sees."""
FILL_LIGHT = (np.array([-1.0, -0.4, 0.7]) / np.linalg.norm([-1.0, -0.4, 0.7]), 0.25)
"""A weaker light from the opposite side, so faces turned away from the key light differ too."""


def shade(normals: np.ndarray) -> np.ndarray:
    """Baked brightness (N,) in (0, 1] of unit world normals (N, 3): ambient + key + fill Lambert terms.

    The six axis-aligned faces get 0.91 (+Y), 0.67 (+X), 0.61 (-X), 0.56 (+Z), 0.50 (-Y) and 0.45 (-Z):
    all at least 0.05 apart, so faces and the edges between them can be told apart from any side. The
    default camera sees +Y, +X and -Z (0.91, 0.67, 0.45).
    """
    (key_dir, key), (fill_dir, fill) = KEY_LIGHT, FILL_LIGHT
    lit = (
        AMBIENT + key * np.clip(normals @ key_dir, 0.0, None) + fill * np.clip(normals @ fill_dir, 0.0, None)
    )
    return np.clip(lit, 0.0, 1.0)


@dataclass(frozen=True, eq=False)
class ShapeGeometry:
    """One shape's render data in its local frame.

    Attributes:
        triangles: (T, 3, 3) float64 triangle corners.
        normals: (T, 3) float64 unit face normals.
        snap_positions: (S, 3) snap frame origins.
        snap_polarities: (S,) int8, +1 stud / -1 anti-stud.
        snap_ids: (S,) int32 snap indices (Snap.index).
    """

    triangles: np.ndarray
    normals: np.ndarray
    snap_positions: np.ndarray
    snap_polarities: np.ndarray
    snap_ids: np.ndarray


@functools.lru_cache(maxsize=256)
def shape_geometry(shape: BrickShape) -> ShapeGeometry:
    """Unrolled triangles and face normals of a shape's mesh, studs included (cached per shape).

    The stud cylinders' base caps are dropped: they lie on the body face the stud stands on, facing
    into the body, so they can never be seen (a quarter of a stud's triangles).
    """
    mesh = shape.mesh
    triangles = np.asarray(mesh.vertices, dtype=np.float64)[np.asarray(mesh.faces)]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    keep = lengths > 1e-12  # degenerate triangles draw nothing
    triangles, normals = triangles[keep], normals[keep] / lengths[keep, None]
    keep = ~_hidden_stud_caps(shape, triangles, normals)
    triangles, normals = triangles[keep], normals[keep]
    return ShapeGeometry(
        triangles=triangles,
        normals=normals,
        snap_positions=np.asarray(shape.snap_positions, dtype=np.float64).reshape(-1, 3),
        snap_polarities=np.asarray(shape.snap_polarities, dtype=np.int8),
        snap_ids=np.array([s.index for s in shape.snaps], dtype=np.int32),
    )


def _hidden_stud_caps(shape: BrickShape, triangles: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """(T,) mask of triangles on a stud's base disc that face back into the body (-axis)."""
    hidden = np.zeros(len(triangles), dtype=bool)
    for snap in shape.snaps:
        if snap.polarity != Polarity.STUD:
            continue
        rel = triangles - snap.position  # (T, 3, 3)
        height = rel @ snap.axis  # (T, 3) along the insertion axis
        lateral = np.linalg.norm(rel - height[..., None] * snap.axis, axis=2)
        on_base = (np.abs(height) < 1e-6).all(axis=1) & (lateral <= STUD_RADIUS + 1e-6).all(axis=1)
        hidden |= on_base & (normals @ snap.axis < -0.999)
    return hidden


@dataclass(frozen=True, eq=False)
class InstanceGeometry:
    """One instance's world-space render data.

    Attributes:
        vertices: (3T, 7) float32 interleaved x, y, z, r, g, b, a: three vertices per triangle, baked
            RGBA in [0, 1] (alpha 1: transparent colours are drawn opaque).
        snap_positions: (S, 3) float64 world snap origins.
        snap_polarities: (S,) int8.
        snap_ids: (S,) int32.
    """

    vertices: np.ndarray
    snap_positions: np.ndarray
    snap_polarities: np.ndarray
    snap_ids: np.ndarray


def instance_geometry(shape: BrickShape, color_code: int, pose: np.ndarray) -> InstanceGeometry:
    """Transform a shape to a pose and bake its lighting."""
    geo = shape_geometry(shape)
    rot, trans = pose[:3, :3], pose[:3, 3]
    world_normals = geo.normals @ rot.T
    rgb = np.asarray(ldraw_color(color_code).rgb, dtype=np.float64) / 255.0
    vertices = np.ones((len(world_normals), 3, 7), dtype=np.float32)
    vertices[:, :, :3] = geo.triangles @ rot.T + trans
    vertices[:, :, 3:6] = (rgb[None, :] * shade(world_normals)[:, None])[:, None, :]
    snaps = geo.snap_positions @ rot.T + trans
    return InstanceGeometry(vertices.reshape(-1, 7), snaps, geo.snap_polarities, geo.snap_ids)


@dataclass(frozen=True, eq=False)
class MergedGeometry:
    """A whole scene's render data: one vertex soup for the colour pass, every snap for the snap maps.

    Attributes:
        vertices: (V, 7) float32 interleaved positions and baked RGBA (see InstanceGeometry).
        snap_positions: (S, 3) float64 world positions.
        snap_polarities: (S,) int8.
        snap_labels: (S, 2) int32 (instance id, snap id).
    """

    vertices: np.ndarray
    snap_positions: np.ndarray
    snap_polarities: np.ndarray
    snap_labels: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        """(V, 3) float32 vertex positions (a view)."""
        return self.vertices[:, :3]

    @property
    def colors(self) -> np.ndarray:
        """(V, 4) float32 baked RGBA (a view)."""
        return self.vertices[:, 3:]

    @property
    def empty(self) -> bool:
        """True when there is nothing to draw."""
        return len(self.vertices) == 0


_Key = tuple[BrickShape, int, bytes]


class GeometryCache:
    """Per-instance world geometry keyed by (shape, colour, pose), so an edit re-transforms only what moved.

    Entries used by the latest two `merge` calls are kept (so a renderer that alternates between two
    scenes, say the current one and a target, reuses both); older ones are dropped. ``hits`` and
    ``misses`` count reuses and fresh transforms (for tests and benchmarks).
    """

    def __init__(self) -> None:
        self._entries: dict[_Key, InstanceGeometry] = {}
        self._previous: dict[_Key, InstanceGeometry] = {}
        self.hits = 0
        self.misses = 0

    def merge(self, instances: Iterable[tuple[int, BrickShape, int, np.ndarray]]) -> MergedGeometry:
        """Merged geometry of (instance id, shape, colour code, pose) tuples, reusing cached instances."""
        fresh: dict[_Key, InstanceGeometry] = {}
        parts: list[tuple[int, InstanceGeometry]] = []
        for iid, shape, code, pose in instances:
            pose = np.asarray(pose, dtype=np.float64)
            key = (shape, int(code), pose.tobytes())
            geo = fresh.get(key) or self._entries.get(key) or self._previous.get(key)
            if geo is None:
                geo = instance_geometry(shape, int(code), pose)
                self.misses += 1
            else:
                self.hits += 1
            fresh[key] = geo
            parts.append((int(iid), geo))
        if fresh.keys() != self._entries.keys():
            self._previous = self._entries
        self._entries = fresh
        return _concatenate(parts)


def _concatenate(parts: list[tuple[int, InstanceGeometry]]) -> MergedGeometry:
    if not parts:
        return MergedGeometry(
            np.zeros((0, 7), np.float32),
            np.zeros((0, 3)),
            np.zeros(0, np.int8),
            np.zeros((0, 2), np.int32),
        )
    geos = [g for _, g in parts]
    labels = np.concatenate(
        [np.column_stack([np.full(len(g.snap_ids), iid, np.int32), g.snap_ids]) for iid, g in parts]
    ).astype(np.int32)
    return MergedGeometry(
        vertices=np.concatenate([g.vertices for g in geos]),
        snap_positions=np.concatenate([g.snap_positions for g in geos]).reshape(-1, 3),
        snap_polarities=np.concatenate([g.snap_polarities for g in geos]),
        snap_labels=labels.reshape(-1, 2),
    )
