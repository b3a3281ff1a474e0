"""Parametric geometry builders: bodies, prisms, studs and snap grids for catalog parts."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import trimesh

from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rot_x, transform
from common.bricks.shape import (
    COLLISION_MARGIN,
    PLATE_HEIGHT,
    STUD_HEIGHT,
    STUD_PITCH,
    STUD_RADIUS,
    BrickShape,
    ConvexElement,
    Polarity,
    Snap,
    SnapKind,
    _box_corners,
)

STUD_SECTIONS = 8
"""Cylinder sections per stud: low-poly on purpose, per-vertex cost dominates CPU rendering."""


def box_element(lo: Sequence[float] | np.ndarray, hi: Sequence[float] | np.ndarray) -> ConvexElement:
    """Collision box between corners lo and hi, shrunk by the collision margin."""
    lo_a = np.asarray(lo, dtype=np.float64) + COLLISION_MARGIN
    hi_a = np.asarray(hi, dtype=np.float64) - COLLISION_MARGIN
    return ConvexElement(_box_corners(lo_a, hi_a))


def box_mesh(lo: Sequence[float] | np.ndarray, hi: Sequence[float] | np.ndarray) -> trimesh.Trimesh:
    """Visual box mesh between corners lo and hi."""
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return trimesh.creation.box(extents=hi_a - lo_a, transform=transform(translation=(lo_a + hi_a) / 2))


def prism_mesh(outline_xz: Sequence[tuple[float, float]], y_lo: float, y_hi: float) -> trimesh.Trimesh:
    """Vertical prism over a convex outline given counter-clockwise seen from +Y."""
    ring = np.asarray(outline_xz, dtype=np.float64)
    n = len(ring)
    bottom = np.column_stack([ring[:, 0], np.full(n, y_lo), ring[:, 1]])
    top = np.column_stack([ring[:, 0], np.full(n, y_hi), ring[:, 1]])
    faces: list[tuple[int, int, int]] = []
    for i in range(1, n - 1):  # fans: top faces up, bottom faces down
        faces.append((n, n + i + 1, n + i))
        faces.append((0, i, i + 1))
    for i in range(n):
        j = (i + 1) % n
        faces.append((i, n + i, n + j))
        faces.append((i, n + j, j))
    mesh = trimesh.Trimesh(np.vstack([bottom, top]), np.array(faces), process=False)
    mesh.fix_normals()
    return mesh


def prism_element(outline_xz: Sequence[tuple[float, float]], y_lo: float, y_hi: float) -> ConvexElement:
    """Collision prism over a convex outline, shrunk by the collision margin on every face."""
    ring = np.asarray(outline_xz, dtype=np.float64)
    centre = ring.mean(axis=0)
    inset: list[np.ndarray] = []
    n = len(ring)
    for i in range(n):
        # Move each vertex inward along the bisector so that each edge moves in by the margin.
        prev_e, next_e = ring[i] - ring[i - 1], ring[(i + 1) % n] - ring[i]
        normals = [np.array([e[1], -e[0]]) / np.linalg.norm(e) for e in (prev_e, next_e)]
        normals = [nv if np.dot(nv, centre - ring[i]) > 0 else -nv for nv in normals]
        bis = normals[0] + normals[1]
        cos_half = np.dot(bis / np.linalg.norm(bis), normals[0])
        inset.append(ring[i] + bis / np.linalg.norm(bis) * COLLISION_MARGIN / cos_half)
    pts = np.array(inset)
    lo, hi = y_lo + COLLISION_MARGIN, y_hi - COLLISION_MARGIN
    verts = np.vstack([np.column_stack([pts[:, 0], np.full(n, y), pts[:, 1]]) for y in (lo, hi)])
    return ConvexElement(verts)


def stud_mesh(frame: np.ndarray) -> trimesh.Trimesh:
    """A stud cylinder standing on the snap frame, along its +Y."""
    to_y = transform(rot_x(-1))  # trimesh cylinders run along +Z; turn them onto +Y
    lift = transform(translation=np.array([0.0, STUD_HEIGHT / 2, 0.0]))
    cyl = trimesh.creation.cylinder(radius=STUD_RADIUS, height=STUD_HEIGHT, sections=STUD_SECTIONS)
    cyl.apply_transform(frame @ lift @ to_y)
    return cyl


def grid_positions(nx: int, nz: int) -> list[tuple[float, float]]:
    """Stud centres (x, z) of an nx by nz footprint centred on the origin."""
    return [
        (STUD_PITCH * (i - (nx - 1) / 2), STUD_PITCH * (j - (nz - 1) / 2))
        for i in range(nx)
        for j in range(nz)
    ]


def cells_inside(outline_xz: Sequence[tuple[float, float]], nx: int, nz: int) -> list[tuple[float, float]]:
    """Lattice stud centres of an nx by nz footprint whose whole 20x20 cell lies inside a convex outline."""
    ring = np.asarray(outline_xz, dtype=np.float64)
    edges = np.roll(ring, -1, axis=0) - ring
    # The sign of the signed area tells the winding, so either orientation of the outline works.
    winding = np.sign(np.sum(ring[:, 0] * np.roll(ring[:, 1], -1) - np.roll(ring[:, 0], -1) * ring[:, 1]))
    half = STUD_PITCH / 2
    inside: list[tuple[float, float]] = []
    for cx, cz in grid_positions(nx, nz):
        corners = np.array([[cx + sx * half, cz + sz * half] for sx in (-1, 1) for sz in (-1, 1)])
        rel = corners[:, None, :] - ring[None, :, :]
        cross = edges[None, :, 0] * rel[..., 1] - edges[None, :, 1] * rel[..., 0]
        if (cross * winding >= -1e-9).all():
            inside.append((cx, cz))
    return inside


def snap_frames(
    positions: Iterable[tuple[float, float, float]], rotation: np.ndarray | None = None
) -> list[np.ndarray]:
    """Snap frames at positions, all with the same rotation (identity: insertion axis +Y)."""
    return [transform(rotation, np.asarray(p, dtype=np.float64)) for p in positions]


def make_snaps(studs: Sequence[np.ndarray], anti_studs: Sequence[np.ndarray]) -> tuple[Snap, ...]:
    """Stud snaps first, then anti-studs, numbered in that order."""
    frames = [(Polarity.STUD, f) for f in studs] + [(Polarity.ANTI_STUD, f) for f in anti_studs]
    return tuple(Snap(i, SnapKind.STUD, pol, f) for i, (pol, f) in enumerate(frames))


def symmetry_set(collision: Sequence[ConvexElement], snaps: Sequence[Snap]) -> tuple[int, ...]:
    """Indices of the orthogonal rotations about the origin that map elements and snaps onto themselves."""

    def snap_key(positions: np.ndarray, axes: np.ndarray) -> list[tuple[float, ...]]:
        pol = [float(s.polarity) for s in snaps]
        rows = np.column_stack([np.round(positions, 3), np.round(axes, 3), pol])
        return sorted(map(tuple, rows.tolist()))

    def element_key(verts_list: list[np.ndarray]) -> list[tuple[tuple[float, ...], ...]]:
        return sorted(tuple(sorted(map(tuple, np.round(v, 3).tolist()))) for v in verts_list)

    positions = np.array([s.position for s in snaps]).reshape(-1, 3)
    axes = np.array([s.axis for s in snaps]).reshape(-1, 3)
    base_snaps = snap_key(positions, axes)
    base_elems = element_key([e.vertices for e in collision])
    found = []
    for idx, r in enumerate(ORTHOGONAL_ROTATIONS):
        if snap_key(positions @ r.T, axes @ r.T) != base_snaps:
            continue
        if element_key([e.vertices @ r.T for e in collision]) != base_elems:
            continue
        found.append(idx)
    return tuple(found)


def assemble_shape(
    name: str,
    class_id: int,
    part: str,
    description: str,
    body: Sequence[trimesh.Trimesh],
    collision: Sequence[ConvexElement],
    snaps: tuple[Snap, ...],
    decoration: Sequence[trimesh.Trimesh] = (),
) -> BrickShape:
    """A BrickShape from body meshes, collision elements and snaps; stud cylinders are added.

    Args:
        decoration: geometry that is drawn but never collides (pins, caps, hinge fingers).
    """
    studs = [stud_mesh(s.frame) for s in snaps if s.polarity == Polarity.STUD and s.kind == SnapKind.STUD]
    mesh = trimesh.util.concatenate([*body, *studs, *decoration])
    assert isinstance(mesh, trimesh.Trimesh)
    return BrickShape(
        name=name,
        class_id=class_id,
        ldraw_part=part,
        description=description,
        mesh=mesh,
        collision=tuple(collision),
        snaps=snaps,
        symmetry=symmetry_set(collision, snaps),
    )


def wedge(
    class_id: int,
    name: str,
    part: str,
    description: str,
    nx: int,
    nz: int,
    outline: list[tuple[float, float]],
) -> BrickShape:
    """A plate with a convex, non-rectangular outline (wings, cut corners); studs on whole cells only."""
    cells = cells_inside(outline, nx, nz)
    snaps = make_snaps(
        snap_frames((x, 0.0, z) for x, z in cells),
        snap_frames((x, -PLATE_HEIGHT, z) for x, z in cells),
    )
    body = prism_mesh(outline, -PLATE_HEIGHT, 0.0)
    return assemble_shape(
        name, class_id, part, description, [body], [prism_element(outline, -PLATE_HEIGHT, 0.0)], snaps
    )


def rect(class_id: int, part: str, nx: int, nz: int, plates: int) -> BrickShape:
    """A plain plate (plates=1) or brick (plates=3), nx studs along X by nz along Z."""
    kind = "plate" if plates == 1 else "brick"
    height = plates * PLATE_HEIGHT
    half = np.array([nx * STUD_PITCH / 2, 0.0, nz * STUD_PITCH / 2])
    lo, hi = -half - [0, height, 0], half
    cells = grid_positions(nx, nz)
    snaps = make_snaps(
        snap_frames((x, 0.0, z) for x, z in cells),
        snap_frames((x, -height, z) for x, z in cells),
    )
    small, large = sorted((nx, nz))
    return assemble_shape(
        f"{kind}_{small}x{large}",
        class_id,
        part,
        f"{kind.capitalize()} {small} x {large}",
        [box_mesh(lo, hi)],
        [box_element(lo, hi)],
        snaps,
    )
