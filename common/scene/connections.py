"""Connection detection: a spatial hash of world snap frames, updated incrementally on every edit."""

from __future__ import annotations

import math

import numpy as np

from common.bricks.shape import BrickShape

CONNECT_DISTANCE = 2.0
"""LDU: a stud and an anti-stud connect when their frames coincide within this distance."""
AXIS_DOT = 0.99
"""Minimum cosine between the two insertion axes (they point the same way when mated)."""
_CELL = 4.0

Edge = tuple[int, int, int, int]
"""(instance_a, instance_b, snap_a, snap_b)."""


class ConnectionIndex:
    """Edges between instances, found geometrically.

    Snaps are hashed into 4-LDU cells by world position, one table per polarity; adding or moving
    one instance only queries that instance's snaps, so an edit costs O(snaps of the edited brick).

    Args:
        check_axes: require aligned insertion axes (default). LTRON checks distance only; pass False
            to reproduce its edge counts.
    """

    def __init__(self, check_axes: bool = True) -> None:
        self.check_axes = check_axes
        self._cells: dict[int, dict[tuple[int, int, int], list[tuple[int, int]]]] = {1: {}, -1: {}}
        self._world: dict[int, tuple[np.ndarray, np.ndarray, BrickShape]] = {}
        self._lists: dict[int, tuple[list[list[float]], list[list[float]], BrickShape]] = {}
        """The same, positions and axes as Python lists: the partner search reads them one float at a
        time, where indexing numpy arrays costs a scalar object per read."""
        self._keys: dict[int, list[tuple[int, tuple[int, int, int]]]] = {}
        self._edges: dict[int, dict[int, tuple[int, int]]] = {}  # inst -> snap -> (other, other_snap)

    def add(self, instance_id: int, shape: BrickShape, pose: np.ndarray) -> None:
        """Index an instance at a pose and connect its snaps to compatible neighbours."""
        rot, trans = pose[:3, :3], pose[:3, 3]
        positions = shape.snap_positions @ rot.T + trans
        axes = shape.snap_axes @ rot.T
        self._world[instance_id] = (positions, axes, shape)
        pos_list, axes_list = positions.tolist(), axes.tolist()
        self._lists[instance_id] = (pos_list, axes_list, shape)
        self._edges[instance_id] = {}
        keys = []
        for snap, (p, pol) in enumerate(zip(pos_list, shape.snap_polarities.tolist(), strict=True)):
            key = (math.floor(p[0] / _CELL), math.floor(p[1] / _CELL), math.floor(p[2] / _CELL))
            self._cells[pol].setdefault(key, []).append((instance_id, snap))
            keys.append((pol, key))
            partner = self._find_partner(instance_id, snap, p, axes_list[snap], -pol, shape)
            if partner is not None:
                other, other_snap = partner
                self._edges[instance_id][snap] = partner
                self._edges[other][other_snap] = (instance_id, snap)
        self._keys[instance_id] = keys

    def remove(self, instance_id: int) -> None:
        """Drop an instance and every edge it takes part in."""
        for snap, (pol, key) in enumerate(self._keys.pop(instance_id)):
            bucket = self._cells[pol][key]
            bucket.remove((instance_id, snap))
            if not bucket:
                del self._cells[pol][key]
        for other, other_snap in self._edges.pop(instance_id).values():
            del self._edges[other][other_snap]
        del self._world[instance_id]
        del self._lists[instance_id]

    def move(self, instance_id: int, shape: BrickShape, pose: np.ndarray) -> None:
        """Re-index an instance after its pose changed."""
        self.remove(instance_id)
        self.add(instance_id, shape, pose)

    def clear(self) -> None:
        """Remove everything."""
        for table in self._cells.values():
            table.clear()
        self._world.clear()
        self._lists.clear()
        self._keys.clear()
        self._edges.clear()

    def _find_partner(
        self, instance_id: int, snap: int, p: list[float], axis: list[float], polarity: int, shape: BrickShape
    ) -> tuple[int, int] | None:
        table = self._cells[polarity]
        if not table:
            return None
        kind = shape.snaps[snap].kind
        lo = [math.floor((c - CONNECT_DISTANCE) / _CELL) for c in p]
        hi = [math.floor((c + CONNECT_DISTANCE) / _CELL) for c in p]
        for kx in range(lo[0], hi[0] + 1):
            for ky in range(lo[1], hi[1] + 1):
                for kz in range(lo[2], hi[2] + 1):
                    for other, other_snap in table.get((kx, ky, kz), ()):
                        if other == instance_id:
                            continue
                        o_pos, o_axes, o_shape = self._lists[other]
                        q = o_pos[other_snap]
                        d2 = (q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2 + (q[2] - p[2]) ** 2
                        if d2 > CONNECT_DISTANCE**2 or o_shape.snaps[other_snap].kind != kind:
                            continue
                        a = o_axes[other_snap]
                        if self.check_axes and a[0] * axis[0] + a[1] * axis[1] + a[2] * axis[2] < AXIS_DOT:
                            continue
                        if other_snap in self._edges[other]:
                            continue
                        return other, other_snap
        return None

    def neighbours(self, instance_id: int) -> set[int]:
        """Instances connected to this one."""
        return {other for other, _ in self._edges[instance_id].values()}

    def edges_of(self, instance_id: int) -> dict[int, tuple[int, int]]:
        """This instance's connected snaps: snap -> (other instance, other snap)."""
        return dict(self._edges[instance_id])

    def is_connected(self, instance_id: int, snap: int) -> bool:
        """Whether a snap of an instance is mated."""
        return snap in self._edges[instance_id]

    def edges(self) -> list[Edge]:
        """Every edge in both directions, sorted."""
        out = [(a, b, sa, sb) for a, snaps in self._edges.items() for sa, (b, sb) in snaps.items()]
        out.sort()
        return out

    def world_snaps(self, instance_id: int) -> tuple[np.ndarray, np.ndarray]:
        """World snap positions (K, 3) and insertion axes (K, 3) of an instance."""
        positions, axes, _ = self._world[instance_id]
        return positions, axes
