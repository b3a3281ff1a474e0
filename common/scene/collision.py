"""Collision checks with python-fcl: static interpenetration and LTRON's slide-out motion rule."""

from __future__ import annotations

import functools

import fcl
import numpy as np
import trimesh

from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rotation_index
from common.bricks.shape import CLEARANCE, BrickShape, ConvexElement

_AXIS_ROTATIONS: dict[bytes, int] = {(r + 0.0).tobytes(): i for i, r in enumerate(ORTHOGONAL_ROTATIONS)}
"""Exact bytes of the 24 axis-aligned rotations (adding 0.0 turns -0.0 into 0.0) -> index."""


@functools.lru_cache(maxsize=4096)
def static_elements(shape: BrickShape) -> tuple[ConvexElement, ...]:
    """The shape's own collision elements (cached per shape)."""
    return shape.collision


@functools.lru_cache(maxsize=65536)
def swept_elements(shape: BrickShape, snap_index: int) -> tuple[ConvexElement, ...]:
    """The volume the shape passes through sliding off along a snap's release direction.

    The slide length is the part's thickness along that direction plus CLEARANCE (LTRON's rule), and
    the volume includes the starting position, so a free sweep implies a free static pose.
    """
    snap = shape.snaps[snap_index]
    direction = snap.release_direction
    distance = shape.extent_along(direction) + CLEARANCE
    return tuple(e.swept(direction, distance) for e in shape.collision)


def _axis_index(rotation: np.ndarray) -> int | None:
    """Index of an axis-aligned rotation (exact, or within 1e-9 of one), else None."""
    index = _AXIS_ROTATIONS.get((rotation + 0.0).tobytes())
    if index is not None:
        return index
    try:
        return rotation_index(rotation, atol=1e-9)
    except ValueError:
        return None


class _Turned:
    """A collision element turned by one of the 24 axis-aligned rotations, for an unrotated fcl object.

    fcl bounds a rotated object by the cube around its bounding sphere, so a turned 2x6 plate would
    overlap half its neighbourhood in the broadphase and every such pair would need a narrowphase.
    Baking the turn into the geometry keeps every object unrotated and its bounding box tight.
    """

    __slots__ = ("box", "centre", "convex")

    def __init__(self, element: ConvexElement, rotation: np.ndarray) -> None:
        lo, hi = element.vertices.min(axis=0), element.vertices.max(axis=0)
        self.centre = rotation @ ((lo + hi) / 2.0)
        """Centre of the turned element in the brick frame (the fcl object's position there)."""
        self.box: tuple[float, float, float] | None = None
        self.convex: tuple[np.ndarray, int, np.ndarray] | None = None
        if element.is_axis_box():
            x, y, z = (np.abs(rotation) @ (hi - lo)).tolist()
            self.box = (x, y, z)
        else:
            vertices, count, faces = _hull(element)
            self.convex = (vertices @ rotation.T, count, faces)

    def geometry(self) -> fcl.CollisionGeometry:
        """A new fcl geometry (world objects need their own: contacts name owners by geometry)."""
        if self.box is not None:
            return fcl.Box(*self.box)
        assert self.convex is not None
        return fcl.Convex(*self.convex)


@functools.lru_cache(maxsize=65536)
def _hull(element: ConvexElement) -> tuple[np.ndarray, int, np.ndarray]:
    """Convex hull vertices (centred on the element's box centre), face count, fcl face list."""
    hull = trimesh.convex.convex_hull(element.vertices)
    faces = np.hstack([np.full((len(hull.faces), 1), 3), hull.faces]).ravel().astype(np.int32)
    return np.asarray(hull.vertices, dtype=np.float64) - element.fcl_offset, len(hull.faces), faces


@functools.lru_cache(maxsize=262144)
def _turned(element: ConvexElement, index: int) -> _Turned:
    return _Turned(element, ORTHOGONAL_ROTATIONS[index])


@functools.lru_cache(maxsize=262144)
def _turned_query(element: ConvexElement, index: int) -> tuple[fcl.CollisionObject, np.ndarray]:
    # One reusable, unrotated query object per (element, turn); re-posing it is a translation.
    piece = _turned(element, index)
    return fcl.CollisionObject(piece.geometry(), fcl.Transform()), piece.centre


@functools.lru_cache(maxsize=65536)
def _local_query(element: ConvexElement) -> tuple[fcl.CollisionObject, np.ndarray]:
    # Queries at poses that are not axis-aligned keep the rotation in the fcl transform.
    return fcl.CollisionObject(element.fcl_geometry(), fcl.Transform()), element.fcl_offset


def _fcl_transform(pose: np.ndarray, offset: np.ndarray) -> fcl.Transform:
    rot = pose[:3, :3]
    return fcl.Transform(rot, rot @ offset + pose[:3, 3])


class CollisionWorld:
    """The fcl broadphase of one scene: one fcl object per collision element of every instance.

    Instances at axis-aligned poses (all lattice poses) get geometry turned into world axes, so
    every fcl object is unrotated and its broadphase box tight. Query objects are cached per
    (element, turn) and reused, so a check costs one broadphase query per element plus a
    narrowphase only for pairs whose boxes really overlap.
    """

    def __init__(self) -> None:
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        # instance -> (turn index or None, [(fcl object, position of the object in the brick frame, geom id)])
        self._objects: dict[int, tuple[int | None, list[tuple[fcl.CollisionObject, np.ndarray, int]]]] = {}
        self._shapes: dict[int, BrickShape] = {}
        self._owner: dict[int, int] = {}  # id(python fcl geometry) -> instance id
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)

    def _register(self, instance_id: int, shape: BrickShape, pose: np.ndarray) -> None:
        index = _axis_index(pose[:3, :3])
        objs = []
        for element in shape.collision:
            if index is None:
                geom, offset = element.fcl_geometry(), element.fcl_offset
                obj = fcl.CollisionObject(geom, _fcl_transform(pose, offset))
            else:
                piece = _turned(element, index)
                geom, offset = piece.geometry(), piece.centre
                obj = fcl.CollisionObject(geom, fcl.Transform(offset + pose[:3, 3]))
            self._owner[id(geom)] = instance_id
            objs.append((obj, offset, id(geom)))
            self._manager.registerObject(obj)
        self._objects[instance_id] = (index, objs)
        self._shapes[instance_id] = shape

    def _unregister(self, instance_id: int) -> None:
        _, objs = self._objects.pop(instance_id)
        del self._shapes[instance_id]
        for obj, _, geom_id in objs:
            self._manager.unregisterObject(obj)
            del self._owner[geom_id]

    def add(self, instance_id: int, shape: BrickShape, pose: np.ndarray) -> None:
        """Register an instance's elements at a pose."""
        if instance_id in self._objects:
            raise ValueError(f"instance {instance_id} is already in the collision world")
        self._register(instance_id, shape, pose)
        self._manager.update()

    def remove(self, instance_id: int) -> None:
        """Unregister an instance."""
        self._unregister(instance_id)
        self._manager.update()

    def move(self, instance_id: int, pose: np.ndarray) -> None:
        """Move a registered instance to a new pose."""
        index, objs = self._objects[instance_id]
        new_index = _axis_index(pose[:3, :3])
        if new_index is not None and new_index == index:  # a translation: re-position the objects
            translation = pose[:3, 3]
            for obj, offset, _ in objs:
                obj.setTranslation(offset + translation)
                self._manager.update(obj)
        elif new_index is None and index is None:
            for obj, offset, _ in objs:
                obj.setTransform(_fcl_transform(pose, offset))
                self._manager.update(obj)
        else:  # the turn changed: the turned geometry changes with it
            shape = self._shapes[instance_id]
            self._unregister(instance_id)
            self._register(instance_id, shape, pose)
            self._manager.update()

    def clear(self) -> None:
        """Remove everything."""
        self._manager.clear()
        self._objects.clear()
        self._shapes.clear()
        self._owner.clear()

    def first_hit(
        self, elements: tuple[ConvexElement, ...], pose: np.ndarray, ignore: int | None = None
    ) -> int | None:
        """Instance id of the first registered instance the elements at pose overlap, or None."""
        hit: list[int] = []

        def callback(o1: fcl.CollisionObject, o2: fcl.CollisionObject, _: object) -> bool:
            result = fcl.CollisionResult()
            if not fcl.collide(o1, o2, self._request, result):
                return False
            contact = result.contacts[0]
            owner = self._owner.get(id(contact.o1), self._owner.get(id(contact.o2)))
            if owner is None or owner == ignore:
                return False
            hit.append(owner)
            return True

        index = _axis_index(pose[:3, :3])
        translation = pose[:3, 3]
        for element in elements:
            if index is None:
                query, offset = _local_query(element)
                query.setTransform(_fcl_transform(pose, offset))
            else:
                query, offset = _turned_query(element, index)
                query.setTranslation(offset + translation)
            self._manager.collide(query, None, callback)
            if hit:
                return hit[0]
        return None

    def static_hit(self, shape: BrickShape, pose: np.ndarray, ignore: int | None = None) -> int | None:
        """The instance that the shape at pose interpenetrates, or None (touching is allowed)."""
        return self.first_hit(static_elements(shape), pose, ignore)

    def slide_hit(
        self, shape: BrickShape, pose: np.ndarray, snap_index: int, ignore: int | None = None
    ) -> int | None:
        """The instance blocking the shape at pose from sliding off along a snap, or None."""
        return self.first_hit(swept_elements(shape, snap_index), pose, ignore)
