"""Collision checks with python-fcl: static interpenetration and LTRON's slide-out motion rule."""

from __future__ import annotations

import functools

import fcl
import numpy as np

from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rotation_index
from common.bricks.shape import CLEARANCE, BrickShape, ConvexElement

_AXIS_ROTATIONS: dict[bytes, int] = {(r + 0.0).tobytes(): i for i, r in enumerate(ORTHOGONAL_ROTATIONS)}
"""Exact bytes of the 24 axis-aligned rotations (adding 0.0 turns -0.0 into 0.0) -> index."""

_FINE_CACHE_LIMIT = 1 << 18
"""Entries of the fine-check memo (group pair and relative lattice offset -> hit) before it is reset."""

_FINE_MEMO: dict[tuple[object, object, tuple[float, float, float]], bool] = {}
"""The fine-check memo, shared by every CollisionWorld of the process: the answer depends only on the
two turned layers and their offset, and every new scene (one per reset) meets the same few pairs
again; a per-world memo started empty at every scene. The turned layers are lru-cached objects, and a
key holds its own, so an evicted layer's key cannot be taken by a new one."""

Group = tuple[ConvexElement, ...]
"""The collision elements of one shape (static, or swept along a snap)."""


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

    __slots__ = ("box", "centre", "convex", "hi", "lo")

    def __init__(self, element: ConvexElement, rotation: np.ndarray) -> None:
        lo, hi = element.vertices.min(axis=0), element.vertices.max(axis=0)
        self.centre = rotation @ ((lo + hi) / 2.0)
        """Centre of the turned element in the brick frame (the fcl object's position there)."""
        half = np.abs(rotation) @ (hi - lo) / 2.0
        self.lo, self.hi = self.centre - half, self.centre + half
        """Bounding box of the turned element in the brick frame."""
        self.box: tuple[float, float, float] | None = None
        self.convex: tuple[np.ndarray, int, np.ndarray] | None = None
        if element.is_axis_box():
            x, y, z = (2.0 * half).tolist()
            self.box = (x, y, z)
        else:
            vertices, count, faces = element.fcl_hull
            self.convex = (vertices @ rotation.T, count, faces)

    def geometry(self) -> fcl.CollisionGeometry:
        """A new fcl geometry (world objects need their own: contacts name owners by geometry)."""
        if self.box is not None:
            return fcl.Box(*self.box)
        assert self.convex is not None
        return fcl.Convex(*self.convex)


class _TurnedGroup:
    """A layer of elements under one axis-aligned turn: one fcl stand-in plus each element's box.

    A single element stands for itself (its fcl result is final); a layer of several is stood in for
    by its bounding box, and a hit on that box is settled element by element (CollisionWorld._fine).
    """

    __slots__ = ("centre", "elements", "exact", "his", "is_box", "los", "pieces", "proxy")

    def __init__(self, group: Group, index: int) -> None:
        self.elements = group
        self.pieces = [_turned(e, index) for e in group]
        self.los = np.stack([p.lo for p in self.pieces])
        self.his = np.stack([p.hi for p in self.pieces])
        self.is_box = np.array([p.box is not None for p in self.pieces])
        self.exact = len(self.pieces) == 1
        lo, hi = self.los.min(axis=0), self.his.max(axis=0)
        self.centre = self.pieces[0].centre if self.exact else (lo + hi) / 2.0
        self.proxy: tuple[float, float, float] | None = None if self.exact else tuple((hi - lo).tolist())

    def geometry(self) -> fcl.CollisionGeometry:
        """A new fcl geometry: the element itself, or the layer's bounding box."""
        return self.pieces[0].geometry() if self.proxy is None else fcl.Box(*self.proxy)


@functools.lru_cache(maxsize=262144)
def _turned(element: ConvexElement, index: int) -> _Turned:
    return _Turned(element, ORTHOGONAL_ROTATIONS[index])


@functools.lru_cache(maxsize=262144)
def _turned_group(group: Group, index: int) -> _TurnedGroup:
    return _TurnedGroup(group, index)


@functools.lru_cache(maxsize=262144)
def _turned_query(group: Group, index: int) -> tuple[fcl.CollisionObject, _TurnedGroup]:
    # One reusable, unrotated query object per (layer, turn); re-posing it is a translation.
    turned = _turned_group(group, index)
    return fcl.CollisionObject(turned.geometry(), fcl.Transform()), turned


@functools.lru_cache(maxsize=262144)
def _piece_object(element: ConvexElement, index: int, side: int) -> fcl.CollisionObject:
    # Reusable objects for element-against-element checks; one per side, since a layer can meet itself.
    return fcl.CollisionObject(_turned(element, index).geometry(), fcl.Transform())


def _group_box(group: Group) -> tuple[fcl.CollisionGeometry, np.ndarray]:
    """Fcl stand-in for a layer at a pose that is not axis-aligned, and its centre in the brick frame."""
    if len(group) == 1:
        return group[0].fcl_geometry(), group[0].fcl_offset
    verts = np.concatenate([e.vertices for e in group])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    return fcl.Box(*(hi - lo)), (lo + hi) / 2.0


def _fcl_transform(pose: np.ndarray, offset: np.ndarray) -> fcl.Transform:
    rot = pose[:3, :3]
    return fcl.Transform(rot, rot @ offset + pose[:3, 3])


class _Entry:
    """One broadphase object of an instance: its layer, turn, and where it sits in the brick frame."""

    __slots__ = ("geom_id", "group", "index", "obj", "offset", "turned")

    def __init__(self, group: Group, index: int | None, pose: np.ndarray) -> None:
        self.group, self.index = group, index
        self.turned = None if index is None else _turned_group(group, index)
        if self.turned is None:
            geom, self.offset = _group_box(group)
            self.obj = fcl.CollisionObject(geom, _fcl_transform(pose, self.offset))
        else:
            geom, self.offset = self.turned.geometry(), self.turned.centre
            self.obj = fcl.CollisionObject(geom, fcl.Transform(self.offset + pose[:3, 3]))
        self.geom_id = id(geom)

    @property
    def exact(self) -> bool:
        return len(self.group) == 1


class CollisionWorld:
    """The fcl broadphase of one scene: one fcl object per layer of collision elements of every instance.

    Instances at axis-aligned poses (all lattice poses) get geometry turned into world axes, so every
    fcl object is unrotated and its broadphase box tight. A layer of several elements (studs, the
    walls and tubes under a part) is one box in the broadphase; when two such boxes meet, the elements
    are compared pairwise, and the answer is remembered per layer pair and lattice offset (for the
    process, `_FINE_MEMO`), since stacked bricks meet in the same few ways over and over.
    """

    def __init__(self) -> None:
        self._manager = fcl.DynamicAABBTreeCollisionManager()
        self._objects: dict[int, tuple[int | None, list[_Entry]]] = {}
        self._shapes: dict[int, BrickShape] = {}
        self._poses: dict[int, np.ndarray] = {}
        self._owner: dict[int, tuple[int, _Entry]] = {}  # id(python fcl geometry) -> (instance id, entry)
        self._request = fcl.CollisionRequest(num_max_contacts=1, enable_contact=True)

    def _register(self, instance_id: int, shape: BrickShape, pose: np.ndarray) -> None:
        index = _axis_index(pose[:3, :3])
        entries = []
        entry = _Entry(static_elements(shape), index, pose)
        self._owner[entry.geom_id] = (instance_id, entry)
        entries.append(entry)
        self._manager.registerObject(entry.obj)
        self._objects[instance_id] = (index, entries)
        self._shapes[instance_id] = shape
        self._poses[instance_id] = pose.copy()

    def _unregister(self, instance_id: int) -> None:
        _, entries = self._objects.pop(instance_id)
        del self._shapes[instance_id]
        del self._poses[instance_id]
        for entry in entries:
            self._manager.unregisterObject(entry.obj)
            del self._owner[entry.geom_id]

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
        index, entries = self._objects[instance_id]
        new_index = _axis_index(pose[:3, :3])
        if new_index is not None and new_index == index:  # a translation: re-position the objects
            translation = pose[:3, 3]
            for entry in entries:
                entry.obj.setTranslation(entry.offset + translation)
                self._manager.update(entry.obj)
            self._poses[instance_id] = pose.copy()
        elif new_index is None and index is None:
            for entry in entries:
                entry.obj.setTransform(_fcl_transform(pose, entry.offset))
                self._manager.update(entry.obj)
            self._poses[instance_id] = pose.copy()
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
        self._poses.clear()
        self._owner.clear()

    def first_hit(
        self, elements: tuple[ConvexElement, ...], pose: np.ndarray, ignore: int | None = None
    ) -> int | None:
        """Instance id of the first registered instance the elements at pose overlap, or None."""
        hit: list[int] = []
        index = _axis_index(pose[:3, :3])
        group = elements
        if index is None:
            geom, offset = _group_box(group)
            query = fcl.CollisionObject(geom, _fcl_transform(pose, offset))
        else:
            query, turned = _turned_query(group, index)
            query.setTranslation(turned.centre + pose[:3, 3])

        def callback(o1: fcl.CollisionObject, o2: fcl.CollisionObject, _: object) -> bool:
            result = fcl.CollisionResult()
            if not fcl.collide(o1, o2, self._request, result):
                return False
            contact = result.contacts[0]
            found = self._owner.get(id(contact.o1), self._owner.get(id(contact.o2)))
            if found is None or found[0] == ignore:
                return False
            owner, entry = found
            exact = len(group) == 1 and entry.exact
            if not exact and not self._fine(group, index, pose, entry, self._poses[owner]):
                return False
            hit.append(owner)
            return True

        self._manager.collide(query, None, callback)
        return hit[0] if hit else None

    def _fine(
        self, group: Group, index: int | None, pose: np.ndarray, entry: _Entry, other_pose: np.ndarray
    ) -> bool:
        """Whether any element of a query layer at pose overlaps any element of a registered layer."""
        if index is None or entry.turned is None:
            return _fine_general(group, pose, entry.group, other_pose)
        mine, theirs = _turned_group(group, index), entry.turned
        offset = other_pose[:3, 3] - pose[:3, 3]
        key = (
            mine,
            theirs,
            (round(float(offset[0]), 6), round(float(offset[1]), 6), round(float(offset[2]), 6)),
        )
        known = _FINE_MEMO.get(key)
        if known is None:
            if len(_FINE_MEMO) >= _FINE_CACHE_LIMIT:
                _FINE_MEMO.clear()
            known = _fine_turned(mine, theirs, index, entry.index, np.array(key[2]))
            _FINE_MEMO[key] = known
        return known

    def static_hit(self, shape: BrickShape, pose: np.ndarray, ignore: int | None = None) -> int | None:
        """The instance that the shape at pose interpenetrates, or None (touching is allowed)."""
        return self.first_hit(static_elements(shape), pose, ignore)

    def slide_hit(
        self, shape: BrickShape, pose: np.ndarray, snap_index: int, ignore: int | None = None
    ) -> int | None:
        """The instance blocking the shape at pose from sliding off along a snap, or None."""
        return self.first_hit(swept_elements(shape, snap_index), pose, ignore)


def _fine_turned(
    mine: _TurnedGroup, theirs: _TurnedGroup, index: int, other_index: int | None, offset: np.ndarray
) -> bool:
    """Element-pair overlap of two turned layers, the second shifted by offset (both unrotated)."""
    los, his = theirs.los + offset, theirs.his + offset
    # Closed intervals, as fcl's: shrunk elements that just touch are a 1 LDU overlap of the parts.
    meet = ((mine.los[:, None] <= his[None]) & (los[None] <= mine.his[:, None])).all(axis=2)
    for i, j in zip(*np.nonzero(meet), strict=True):
        if mine.is_box[i] and theirs.is_box[j]:
            return True
        assert other_index is not None
        a = _piece_object(mine.elements[i], index, 0)
        b = _piece_object(theirs.elements[j], other_index, 1)
        a.setTranslation(mine.pieces[i].centre)
        b.setTranslation(theirs.pieces[j].centre + offset)
        if fcl.collide(a, b, fcl.CollisionRequest()):
            return True
    return False


def _fine_general(group: Group, pose: np.ndarray, other: Group, other_pose: np.ndarray) -> bool:
    """Element-pair overlap of two layers at any poses (the slow path, off the lattice)."""
    request = fcl.CollisionRequest()
    for a in group:
        oa = fcl.CollisionObject(a.fcl_geometry(), _fcl_transform(pose, a.fcl_offset))
        for b in other:
            ob = fcl.CollisionObject(b.fcl_geometry(), _fcl_transform(other_pose, b.fcl_offset))
            if fcl.collide(oa, ob, request):
                return True
    return False
