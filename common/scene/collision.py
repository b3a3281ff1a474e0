"""Collision checks with python-fcl: static interpenetration and LTRON's slide-out motion rule."""

from __future__ import annotations

import functools

import fcl
import numpy as np

from common.bricks.shape import CLEARANCE, BrickShape, ConvexElement

_Elements = tuple[tuple[fcl.CollisionGeometry, np.ndarray], ...]


def _fcl_elements(elements: tuple[ConvexElement, ...]) -> _Elements:
    return tuple((e.fcl_geometry(), e.fcl_offset) for e in elements)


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


class CollisionWorld:
    """The fcl broadphase of one scene: one fcl object per collision element of every instance.

    Query geometries are cached per (shape, snap) and reused, so a check costs one broadphase query
    per element plus a narrowphase only for overlapping pairs.
    """

    def __init__(self) -> None:
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        self._objects: dict[int, list[tuple[fcl.CollisionObject, np.ndarray, int]]] = {}
        self._owner: dict[int, int] = {}  # id(python fcl geometry) -> instance id
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)

    def add(self, instance_id: int, shape: BrickShape, pose: np.ndarray) -> None:
        """Register an instance's elements at a pose."""
        if instance_id in self._objects:
            raise ValueError(f"instance {instance_id} is already in the collision world")
        objs = []
        for element in shape.collision:
            # Each world object needs its own geometry: contacts report geometries, which tell owners.
            geom, offset = element.fcl_geometry(), element.fcl_offset
            obj = fcl.CollisionObject(geom, _fcl_transform(pose, offset))
            self._owner[id(geom)] = instance_id
            objs.append((obj, offset, id(geom)))
            self._manager.registerObject(obj)
        self._objects[instance_id] = objs
        self._manager.update()

    def remove(self, instance_id: int) -> None:
        """Unregister an instance."""
        for obj, _, geom_id in self._objects.pop(instance_id):
            self._manager.unregisterObject(obj)
            del self._owner[geom_id]
        self._manager.update()

    def move(self, instance_id: int, pose: np.ndarray) -> None:
        """Move a registered instance to a new pose."""
        for obj, offset, _ in self._objects[instance_id]:
            obj.setTransform(_fcl_transform(pose, offset))
            self._manager.update(obj)

    def clear(self) -> None:
        """Remove everything."""
        self._manager.clear()
        self._objects.clear()
        self._owner.clear()

    def first_hit(self, elements: _Elements, pose: np.ndarray, ignore: int | None = None) -> int | None:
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

        for geom, offset in elements:
            query = _query_object(geom)
            query.setTransform(_fcl_transform(pose, offset))
            self._manager.collide(query, None, callback)
            if hit:
                return hit[0]
        return None

    def static_hit(self, shape: BrickShape, pose: np.ndarray, ignore: int | None = None) -> int | None:
        """The instance that the shape at pose interpenetrates, or None (touching is allowed)."""
        return self.first_hit(_fcl_static(shape), pose, ignore)

    def slide_hit(
        self, shape: BrickShape, pose: np.ndarray, snap_index: int, ignore: int | None = None
    ) -> int | None:
        """The instance blocking the shape at pose from sliding off along a snap, or None."""
        return self.first_hit(_fcl_swept(shape, snap_index), pose, ignore)


@functools.lru_cache(maxsize=4096)
def _fcl_static(shape: BrickShape) -> _Elements:
    return _fcl_elements(static_elements(shape))


@functools.lru_cache(maxsize=65536)
def _fcl_swept(shape: BrickShape, snap_index: int) -> _Elements:
    return _fcl_elements(swept_elements(shape, snap_index))


@functools.lru_cache(maxsize=65536)
def _query_object(geom: fcl.CollisionGeometry) -> fcl.CollisionObject:
    # One reusable query object per cached geometry; fcl objects are cheap to re-pose.
    return fcl.CollisionObject(geom, fcl.Transform())


def _fcl_transform(pose: np.ndarray, offset: np.ndarray) -> fcl.Transform:
    rot = pose[:3, :3]
    return fcl.Transform(rot, rot @ offset + pose[:3, 3])
