"""BrickShape and Snap: the immutable description of one catalog part in its local (+Y up) frame."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum

import fcl
import numpy as np
import trimesh

from common.bricks.hull import convex_hull
from common.bricks.rotations import ORTHOGONAL_ROTATIONS

STUD_PITCH = 20.0
"""LDU between neighbouring studs."""
PLATE_HEIGHT = 8.0
"""LDU height of a plate; a brick is three plates (24 LDU)."""
STUD_RADIUS = 6.0
STUD_HEIGHT = 4.0
CLEARANCE = 24.0
"""Extra LDU a brick must be able to slide beyond its own thickness to be removable (LTRON's value)."""
COLLISION_MARGIN = 0.5
"""LDU each collision element is shrunk by, so that touching faces are not collisions."""


class SnapKind(StrEnum):
    """What a snap mates with: only snaps of the same kind (and opposite polarity) connect."""

    STUD = "stud"
    """Studs (+) and anti-studs (-): the ordinary LEGO connection."""
    WHEEL_PIN = "wheel_pin"
    """The sideways pins of the axle plate 4600 (+) and the hub of a wheel (-)."""
    TIRE = "tire"
    """The rim of a wheel (+) and the bore of a tyre (-); the tyre slides off outwards."""
    HINGE = "hinge"
    """The finger hinge of 4315 (+) and the canopy 2483 (-), released forwards."""
    ROTOR_PIN = "rotor_pin"
    """The vertical pin of tile 2460 (+) and the propeller hub 2479 (-)."""


class Polarity(IntEnum):
    """Snap polarity: studs are male (+), anti-studs (holes, tubes) are female (-)."""

    STUD = 1
    ANTI_STUD = -1


@dataclass(frozen=True, eq=False)
class Snap:
    """A typed, polarised connection point.

    The frame's local +Y is the insertion axis and points the same way for a mated pair: out of the
    stud's brick and into the anti-stud's brick. Mated snaps share position and axis and differ only by
    a roll of k * 90 degrees about Y.
    """

    index: int
    kind: SnapKind
    polarity: Polarity
    frame: np.ndarray

    @property
    def position(self) -> np.ndarray:
        """Local position (3,)."""
        return self.frame[:3, 3]

    @property
    def axis(self) -> np.ndarray:
        """Local insertion axis (3,), unit length."""
        return self.frame[:3, 1]

    @property
    def release_direction(self) -> np.ndarray:
        """Direction this snap's brick moves to come off a partner mated at this snap.

        A stud's partner sits on the +axis side, so its brick leaves along -axis; an anti-stud's
        partner sits on the -axis side, so its brick leaves along +axis.
        """
        return -self.axis if self.polarity == Polarity.STUD else self.axis.copy()


@dataclass(frozen=True, eq=False)
class ConvexElement:
    """One convex piece of collision geometry: its vertices in the shape's local frame."""

    vertices: np.ndarray

    def is_axis_box(self) -> bool:
        """True when the element is an axis-aligned box given by its 8 corners."""
        return self._axis_box

    @functools.cached_property
    def _axis_box(self) -> bool:
        # Asked for every turned copy and every sweep of the element: computed once.
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        if len(self.vertices) != 8:
            return False
        on_faces = np.isclose(self.vertices, lo) | np.isclose(self.vertices, hi)
        return bool(on_faces.all())

    def swept(self, direction: np.ndarray, distance: float) -> ConvexElement:
        """The convex hull of this element moved along direction by 0..distance."""
        moved = np.concatenate([self.vertices, self.vertices + direction * distance])
        if self.is_axis_box() and np.count_nonzero(np.abs(direction) > 1e-9) == 1:
            lo, hi = moved.min(axis=0), moved.max(axis=0)
            return ConvexElement(_box_corners(lo, hi))
        return ConvexElement(convex_hull(moved)[0])

    def fcl_geometry(self) -> fcl.CollisionGeometry:
        """A new python-fcl geometry, centred on the local origin (see fcl_offset).

        New on every call, because scenes tell owners apart by geometry identity; the convex hull
        itself is computed once per element.
        """
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        if self.is_axis_box():
            return fcl.Box(*(hi - lo))
        return fcl.Convex(*self.fcl_hull)

    @functools.cached_property
    def fcl_hull(self) -> tuple[np.ndarray, int, np.ndarray]:
        """fcl.Convex's arguments: hull vertices about fcl_offset, triangle count, fcl's face list."""
        vertices, triangles = convex_hull(self.vertices)
        faces = np.hstack([np.full((len(triangles), 1), 3), triangles]).ravel().astype(np.int32)
        return vertices - self.fcl_offset, len(triangles), faces

    @property
    def fcl_offset(self) -> np.ndarray:
        """Local position of the fcl geometry's origin (the element's box centre)."""
        return (self.vertices.min(axis=0) + self.vertices.max(axis=0)) / 2.0


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@dataclass(frozen=True, eq=False)
class BrickShape:
    """One catalog part: geometry, snaps and identity.

    Local frame: +Y up, origin at the centre of the top face of the main body (LDraw's part origin,
    flipped to +Y up), so a part at the identity pose sits on y <= 0 with its studs above y = 0.
    """

    name: str
    class_id: int
    ldraw_part: str
    description: str
    mesh: trimesh.Trimesh
    collision: tuple[ConvexElement, ...]
    snaps: tuple[Snap, ...]
    symmetry: tuple[int, ...] = field(default=(0,))
    """Indices into ORTHOGONAL_ROTATIONS that map the shape and its snaps onto themselves."""
    snap_positions: np.ndarray = field(init=False, repr=False)
    snap_axes: np.ndarray = field(init=False, repr=False)
    snap_polarities: np.ndarray = field(init=False, repr=False)
    bbox: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        frames = np.stack([s.frame for s in self.snaps]) if self.snaps else np.zeros((0, 4, 4))
        object.__setattr__(self, "snap_positions", frames[:, :3, 3].copy())
        object.__setattr__(self, "snap_axes", frames[:, :3, 1].copy())
        object.__setattr__(self, "snap_polarities", np.array([int(s.polarity) for s in self.snaps], np.int8))
        verts = np.asarray(self.mesh.vertices)
        object.__setattr__(self, "bbox", np.stack([verts.min(axis=0), verts.max(axis=0)]))

    @property
    def symmetry_rotations(self) -> np.ndarray:
        """(S, 3, 3) rotations of the symmetry set, identity first."""
        return ORTHOGONAL_ROTATIONS[list(self.symmetry)]

    def extent_along(self, direction: np.ndarray) -> float:
        """Thickness of the part (mesh bounding box, studs included) along a local direction."""
        return float(np.abs(direction) @ (self.bbox[1] - self.bbox[0]))

    def __repr__(self) -> str:
        return f"BrickShape({self.name!r}, class_id={self.class_id}, ldraw={self.ldraw_part})"
