"""Scene: brick instances with LDU poses (+Y up), kept in sync with collision and connection indexes."""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from common.bricks.catalog import shape_by_id
from common.bricks.shape import BrickShape
from common.scene.assembly import Assembly
from common.scene.collision import CollisionWorld
from common.scene.connections import ConnectionIndex, Edge

WORLD_LIMIT = 3000.0
"""LDU: every brick must stay inside the cube of this half-size (LTRON's DEFAULT_WORLD_BBOX)."""


@dataclass(eq=False)
class Instance:
    """One brick in a scene. Treat as read-only: change poses through Scene.move or the edit ops."""

    id: int
    shape: BrickShape
    color: int
    pose: np.ndarray
    bounds: np.ndarray
    """(2, 3) world bounding box (mesh, studs included)."""


def world_bounds(shape: BrickShape, pose: np.ndarray) -> np.ndarray:
    """(2, 3) world bounding box of a shape at a pose."""
    # Scene generation and the expert ask this thousands of times a scene, for few distinct turns.
    return _turned_bounds(shape, (pose[:3, :3] + 0.0).tobytes()) + pose[:3, 3]


@functools.lru_cache(maxsize=65536)
def _turned_bounds(shape: BrickShape, rotation: bytes) -> np.ndarray:
    """The bounding box of the shape's local box turned by a rotation (its 3x3 float64 bytes).

    From the box's centre and half extents: the turned centre, plus and minus |R| times the half
    extents, which are the extremes of the 8 turned corners for any rotation.
    """
    turn = np.frombuffer(rotation).reshape(3, 3)
    lo, hi = shape.bbox
    centre, half = turn @ ((lo + hi) / 2.0), np.abs(turn) @ ((hi - lo) / 2.0)
    found = np.stack([centre - half, centre + half])
    found.flags.writeable = False  # shared by every caller: world_bounds returns a sum, a new array
    return found


class Scene:
    """Brick instances plus their collision world and connection index.

    Instance ids start at 1 and the lowest free id is reused, so assemblies stay compact. Low-level
    methods (add, remove, move) keep the indexes in sync but enforce no motion rules; the edit ops in
    `common.scene.edits` validate first and change the scene only on success.

    Example:
        scene = Scene()
        a = scene.add(shape_by_name("brick_2x4"), 4, np.eye(4))
        scene.assembly().edges  # (4, E)
    """

    def __init__(self, check_axes: bool = True) -> None:
        self._instances: dict[int, Instance] = {}
        self.collision = CollisionWorld()
        self.connections = ConnectionIndex(check_axes=check_axes)
        self.version = 0
        """Incremented on every change; lets renderers and caches skip unchanged scenes."""

    def __len__(self) -> int:
        return len(self._instances)

    def __contains__(self, instance_id: object) -> bool:
        return instance_id in self._instances

    def __getitem__(self, instance_id: int) -> Instance:
        return self._instances[instance_id]

    def __iter__(self) -> Iterator[Instance]:
        return iter(self.instances())

    def instances(self) -> list[Instance]:
        """Instances sorted by id."""
        return [self._instances[i] for i in sorted(self._instances)]

    def next_id(self) -> int:
        """The id the next added instance will get (the lowest free id >= 1)."""
        i = 1
        while i in self._instances:
            i += 1
        return i

    def add(
        self,
        shape: BrickShape,
        color: int,
        pose: np.ndarray,
        instance_id: int | None = None,
        check_collision: bool = True,
    ) -> int:
        """Add an instance and return its id; ValueError if it collides or the id is taken."""
        pose = np.array(pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise ValueError(f"pose must be a finite 4x4 matrix, got shape {pose.shape}")
        iid = self.next_id() if instance_id is None else int(instance_id)
        if iid < 1 or iid in self._instances:
            raise ValueError(f"instance id {iid} is invalid or already used")
        if check_collision:
            hit = self.collision.static_hit(shape, pose)
            if hit is not None:
                raise ValueError(f"{shape.name} at the given pose collides with instance {hit}")
        self._instances[iid] = Instance(iid, shape, int(color), pose, world_bounds(shape, pose))
        self.collision.add(iid, shape, pose)
        self.connections.add(iid, shape, pose)
        self.version += 1
        return iid

    def remove(self, instance_id: int) -> Instance:
        """Remove an instance and return it."""
        inst = self._instances.pop(instance_id)
        self.collision.remove(instance_id)
        self.connections.remove(instance_id)
        self.version += 1
        return inst

    def move(self, instance_id: int, pose: np.ndarray) -> None:
        """Set an instance's pose (no checks) and update the indexes."""
        inst = self._instances[instance_id]
        inst.pose = np.array(pose, dtype=np.float64)
        inst.bounds = world_bounds(inst.shape, inst.pose)
        self.collision.move(instance_id, inst.pose)
        self.connections.move(instance_id, inst.shape, inst.pose)
        self.version += 1

    def recolor(self, instance_id: int, color: int) -> None:
        """Change an instance's colour."""
        self._instances[instance_id].color = int(color)
        self.version += 1

    def clear(self) -> None:
        """Remove every instance."""
        self._instances.clear()
        self.collision.clear()
        self.connections.clear()
        self.version += 1

    def copy(self) -> Scene:
        """An independent scene with the same instances and ids."""
        out = Scene(check_axes=self.connections.check_axes)
        for inst in self.instances():
            out.add(inst.shape, inst.color, inst.pose, inst.id, check_collision=False)
        return out

    def edges(self) -> list[Edge]:
        """Every connection in both directions: (instance_a, instance_b, snap_a, snap_b)."""
        return self.connections.edges()

    def bounds(self, exclude: int | None = None) -> np.ndarray | None:
        """(2, 3) world bounding box of all instances (except one), or None when there are none."""
        boxes = [inst.bounds for inst in self._instances.values() if inst.id != exclude]
        if not boxes:
            return None
        stacked = np.stack(boxes)
        return np.stack([stacked[:, 0].min(axis=0), stacked[:, 1].max(axis=0)])

    def components(self) -> list[set[int]]:
        """Connected components of the connection graph."""
        seen: set[int] = set()
        out = []
        for start in sorted(self._instances):
            if start in seen:
                continue
            comp, stack = set(), [start]
            while stack:
                i = stack.pop()
                if i in comp:
                    continue
                comp.add(i)
                stack.extend(self.connections.neighbours(i) - comp)
            seen |= comp
            out.append(comp)
        return out

    def assembly(self) -> Assembly:
        """The Assembly record of this scene (arrays sized by the largest instance id)."""
        n = max(self._instances, default=0)
        out = Assembly.empty(n)
        for inst in self._instances.values():
            out.shape[inst.id] = inst.shape.class_id
            out.color[inst.id] = inst.color
            out.pose[inst.id] = inst.pose
        edges = self.edges()
        edge_array = np.array(edges, dtype=np.int64).T if edges else np.zeros((4, 0), np.int64)
        return Assembly(out.shape, out.color, out.pose, edge_array)

    @classmethod
    def from_assembly(cls, assembly: Assembly, check_axes: bool = True) -> Scene:
        """Rebuild a scene from an Assembly record (edges are recomputed from geometry)."""
        scene = cls(check_axes=check_axes)
        for iid in assembly.instance_ids:
            shape = shape_by_id(int(assembly.shape[iid]))
            scene.add(shape, int(assembly.color[iid]), assembly.pose[iid], int(iid), check_collision=False)
        return scene
