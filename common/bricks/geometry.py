"""Parametric geometry builders: bodies, prisms, studs and snap grids for catalog parts."""

from __future__ import annotations

import math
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
WALL = 4.0
"""LDU thickness of the walls around a part's hollow underside (LDraw's cavities are inset by 4)."""
TUBE_RADIUS = 8.0
"""Outer radius of the underside tubes between four studs (LDraw's stud4.dat)."""
PIN_RADIUS = 4.0
"""Radius of the solid pins between the studs of a 1-wide part (LDraw's stud3.dat)."""
STUD_COLLISION_TOP = STUD_HEIGHT - 2 * COLLISION_MARGIN
"""LDU above its base where a stud's collision box ends, margin included (3.0: 1 LDU under its real top)."""
SOLID_FLOOR = STUD_HEIGHT - 0.75
"""LDU above a part's bottom where its solid core starts (3.75 after the margin, 0.75 above the studs
below), so a part seated 0.5 LDU low is tolerated and one seated 1 LDU low is not; the core also
still holds the mid-height of the part's bottom plate (bottom + 4), where occupancy is probed."""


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


def ngon(radius: float, sides: int = 8) -> list[tuple[float, float]]:
    """A regular polygon whose flats, facing the axes, lie at distance `radius` (counter-clockwise).

    Using the apothem keeps a round 1x1 part inside its 20 x 20 cell and makes bounding boxes round.
    """
    corner = radius / math.cos(math.pi / sides)
    return [
        (
            corner * math.cos(2 * math.pi * (k + 0.5) / sides),
            corner * math.sin(2 * math.pi * (k + 0.5) / sides),
        )
        for k in range(sides)
    ]


# The cyclic axis permutation (x, y, z) <- (y, z, x) takes a prism built over (z, y) and extruded along Y
# onto one extruded along X.
_YZX = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def side_prism(
    outline_zy: Sequence[tuple[float, float]], x_lo: float, x_hi: float
) -> tuple[trimesh.Trimesh, ConvexElement]:
    """A prism over a convex side profile (z, y), extruded along X (windscreens, tail fins, clip rings)."""
    mesh = prism_mesh(outline_zy, x_lo, x_hi)  # vertices (z, x, y) in slots (0, 1, 2)
    mesh.apply_transform(transform(_YZX))
    element = prism_element(outline_zy, x_lo, x_hi)
    return mesh, ConvexElement(element.vertices @ _YZX.T)


def stud_mesh(frame: np.ndarray) -> trimesh.Trimesh:
    """A stud cylinder standing on the snap frame, along its +Y."""
    to_y = transform(rot_x(-1))  # trimesh cylinders run along +Z; turn them onto +Y
    lift = transform(translation=np.array([0.0, STUD_HEIGHT / 2, 0.0]))
    cyl = trimesh.creation.cylinder(radius=STUD_RADIUS, height=STUD_HEIGHT, sections=STUD_SECTIONS)
    cyl.apply_transform(frame @ lift @ to_y)
    return cyl


def stud_element(frame: np.ndarray) -> ConvexElement:
    """Collision box of a stud on a snap frame: its 12 x 12 square, up to STUD_COLLISION_TOP along its +Y.

    A box, not a cylinder, so stud-against-wall checks stay box-box; its corners clear the diamond tubes
    (see tube_element) of a correctly seated part above.
    """
    r = STUD_RADIUS - COLLISION_MARGIN
    local = _box_corners(np.array([-r, COLLISION_MARGIN, -r]), np.array([r, STUD_COLLISION_TOP, r]))
    return ConvexElement(local @ frame[:3, :3].T + frame[:3, 3])


def clip_polygon(
    polygon: Sequence[tuple[float, float]], window: Sequence[tuple[float, float]]
) -> list[tuple[float, float]]:
    """The part of a convex polygon inside a convex window (Sutherland-Hodgman); either winding."""
    ring = np.asarray(window, dtype=np.float64)
    winding = np.sign(np.sum(ring[:, 0] * np.roll(ring[:, 1], -1) - np.roll(ring[:, 0], -1) * ring[:, 1]))
    out = [np.asarray(p, dtype=np.float64) for p in polygon]
    for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        edge = b - a

        def side(p: np.ndarray, a: np.ndarray = a, edge: np.ndarray = edge) -> float:
            return float(winding * (edge[0] * (p[1] - a[1]) - edge[1] * (p[0] - a[0])))

        kept: list[np.ndarray] = []
        for i, p in enumerate(out):
            q = out[(i + 1) % len(out)]
            sp, sq = side(p), side(q)
            if sp >= 0:
                kept.append(p)
            if sp * sq < 0:
                kept.append(p + (q - p) * (sp / (sp - sq)))
        out = kept
        if len(out) < 3:
            return []
    return [(float(x), float(z)) for x, z in out]


def tube_element(
    centre: tuple[float, float], y_lo: float, y_hi: float, outline: Sequence[tuple[float, float]]
) -> ConvexElement | None:
    """An underside tube as a diamond (corners on the axes at TUBE_RADIUS), clipped to the part's outline.

    Along the axes it reaches as far as the round tube, so a stud half a pitch off the lattice hits it;
    its flats face the four studs around it, so the square studs of a seated part below clear it.
    """
    cx, cz = centre
    r = TUBE_RADIUS
    diamond = [(cx + r, cz), (cx, cz + r), (cx - r, cz), (cx, cz - r)]
    clipped = clip_polygon(diamond, outline)
    return prism_element(clipped, y_lo, y_hi) if clipped else None


def underside_elements(
    outline: Sequence[tuple[float, float]],
    y_bottom: float,
    tubes: Sequence[tuple[float, float]] = (),
    pins: Sequence[tuple[float, float]] = (),
) -> list[ConvexElement]:
    """The hollow band (STUD_HEIGHT tall) under a part: walls, tubes and pins, but room for the studs below.

    Walls run along the outline's axis-aligned edges only: the angled edges of real wings and cut plates
    are notched over the studs beneath them, so a wall there would refuse correctly seated parts.
    """
    y_top = y_bottom + STUD_HEIGHT
    ring = np.asarray(outline, dtype=np.float64)
    out: list[ConvexElement] = []
    for a, b in zip(ring, np.roll(ring, -1, axis=0), strict=True):
        if not (np.isclose(a[0], b[0]) or np.isclose(a[1], b[1])):
            continue
        centre = ring.mean(axis=0)
        inward = np.sign(centre - a) * (np.isclose(a, b))  # the axis across the edge, towards the inside
        far = np.where(np.isclose(a, b), a + inward * WALL, np.maximum(a, b))
        near = np.where(np.isclose(a, b), a, np.minimum(a, b))
        lo, hi = np.minimum(near, far), np.maximum(near, far)
        rect = [(lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])]
        clipped = clip_polygon(rect, outline)
        if clipped:
            out.append(prism_element(clipped, y_bottom, y_top))
    for centre in tubes:
        tube = tube_element(centre, y_bottom, y_top, outline)
        if tube is not None:
            out.append(tube)
    for x, z in pins:
        out.append(
            box_element((x - PIN_RADIUS, y_bottom, z - PIN_RADIUS), (x + PIN_RADIUS, y_top, z + PIN_RADIUS))
        )
    return out


def lattice_tubes(nx: int, nz: int) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """(tubes, pins) under an nx by nz footprint: tubes amid each 2 x 2 of studs, pins along a 1-wide row."""
    if nx >= 2 and nz >= 2:
        return grid_positions(nx - 1, nz - 1), []
    if nx >= 2 or nz >= 2:
        return [], grid_positions(max(nx - 1, 1), max(nz - 1, 1))
    return [], []


def hollow_box_elements(
    lo: Sequence[float] | np.ndarray, hi: Sequence[float] | np.ndarray
) -> list[ConvexElement]:
    """Collision of a box-shaped part whose underside takes studs: solid core, then walls and tubes below.

    The footprint is a whole number of 20 x 20 cells centred on the box; the core starts SOLID_FLOOR
    above the bottom, over the studs of the part beneath.
    """
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    nx, nz = (round(float(v)) for v in (hi_a - lo_a)[[0, 2]] / STUD_PITCH)
    centre = (lo_a + hi_a) / 2
    tubes, pins = lattice_tubes(nx, nz)
    shift = (
        [(x + centre[0], z + centre[2]) for x, z in tubes],
        [(x + centre[0], z + centre[2]) for x, z in pins],
    )
    outline = [(lo_a[0], lo_a[2]), (hi_a[0], lo_a[2]), (hi_a[0], hi_a[2]), (lo_a[0], hi_a[2])]
    core = box_element((lo_a[0], lo_a[1] + SOLID_FLOOR, lo_a[2]), hi_a)
    return [core, *underside_elements(outline, float(lo_a[1]), *shift)]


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
    """A BrickShape from body meshes, collision elements and snaps; studs are added to both.

    Every stud snap gets a cylinder in the mesh and a box in the collision elements, so studs keep
    parts off the lattice: the collision given here must leave room for the studs of mated parts.

    Args:
        decoration: geometry that is drawn but never collides (pins, caps, hinge fingers).
    """
    stud_frames = [s.frame for s in snaps if s.polarity == Polarity.STUD and s.kind == SnapKind.STUD]
    collision = [*collision, *(stud_element(f) for f in stud_frames)]
    mesh = trimesh.util.concatenate([*body, *(stud_mesh(f) for f in stud_frames), *decoration])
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


def plate_part(
    class_id: int,
    name: str,
    part: str,
    description: str,
    outline: Sequence[tuple[float, float]],
    studs: Sequence[tuple[float, float]],
    anti_studs: Sequence[tuple[float, float]],
    tubes: Sequence[tuple[float, float]],
) -> BrickShape:
    """A one-plate part over a convex outline (wings, cut corners); studs, anti-studs and tubes at (x, z)."""
    snaps = make_snaps(
        snap_frames((x, 0.0, z) for x, z in studs),
        snap_frames((x, -PLATE_HEIGHT, z) for x, z in anti_studs),
    )
    core = prism_element(outline, -PLATE_HEIGHT + SOLID_FLOOR, 0.0)
    collision = [core, *underside_elements(outline, -PLATE_HEIGHT, tubes)]
    body = prism_mesh(outline, -PLATE_HEIGHT, 0.0)
    return assemble_shape(name, class_id, part, description, [body], collision, snaps)


def wedge(
    class_id: int,
    name: str,
    part: str,
    description: str,
    nx: int,
    nz: int,
    outline: list[tuple[float, float]],
) -> BrickShape:
    """A plate_part with studs and anti-studs on the outline's whole cells, tubes between them."""
    cells = cells_inside(outline, nx, nz)
    corners = {(x + dx, z + dz) for x, z in cells for dx in (-10.0, 10.0) for dz in (-10.0, 10.0)}
    # A tube stands where four cells meet, as under a rectangular plate; one between fewer cells would
    # stick out of the cut edge.
    tubes = [
        c
        for c in sorted(corners)
        if all((c[0] + dx, c[1] + dz) in cells for dx in (-10.0, 10.0) for dz in (-10.0, 10.0))
    ]
    return plate_part(class_id, name, part, description, outline, cells, cells, tubes)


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
        hollow_box_elements(lo, hi),
        snaps,
    )
