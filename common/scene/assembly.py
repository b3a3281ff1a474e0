"""The Assembly record: shape[N+1], color[N+1], pose[N+1,4,4], edges[4,E], with id 0 meaning empty."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Assembly:
    """Array view of a scene, indexed by instance id (row 0 is the empty instance).

    Attributes:
        shape: (N+1,) int64 class ids, 0 where no instance has that id.
        color: (N+1,) int64 LDraw colour codes, 0 where empty (also black: use `shape` to test presence).
        pose: (N+1, 4, 4) float64 simulator-frame poses (+Y up, LDU), identity where empty.
        edges: (4, E) int64 rows (instance_a, instance_b, snap_a, snap_b), every edge in both directions.
    """

    shape: np.ndarray
    color: np.ndarray
    pose: np.ndarray
    edges: np.ndarray

    @classmethod
    def empty(cls, max_instances: int = 0) -> Assembly:
        """An assembly with no bricks and room for max_instances ids."""
        n = max_instances + 1
        return cls(
            shape=np.zeros(n, np.int64),
            color=np.zeros(n, np.int64),
            pose=np.tile(np.eye(4), (n, 1, 1)),
            edges=np.zeros((4, 0), np.int64),
        )

    @property
    def instance_ids(self) -> np.ndarray:
        """Ids of the instances present (shape != 0)."""
        return np.flatnonzero(self.shape)

    def __len__(self) -> int:
        return int(np.count_nonzero(self.shape))

    def padded(self, max_instances: int, max_edges: int) -> Assembly:
        """Copy with fixed array sizes (for fixed observation spaces); ValueError if it does not fit."""
        ids = self.instance_ids
        if len(ids) and ids.max() > max_instances:
            raise ValueError(f"instance id {ids.max()} exceeds max_instances={max_instances}")
        if self.edges.shape[1] > max_edges:
            raise ValueError(f"{self.edges.shape[1]} edges exceed max_edges={max_edges}")
        out = Assembly.empty(max_instances)
        n = min(len(self.shape), max_instances + 1)
        out.shape[:n], out.color[:n], out.pose[:n] = self.shape[:n], self.color[:n], self.pose[:n]
        edges = np.zeros((4, max_edges), np.int64)
        edges[:, : self.edges.shape[1]] = self.edges
        return Assembly(out.shape, out.color, out.pose, edges)

    def equals(self, other: Assembly) -> bool:
        """Equality of present instances, colours, edges and poses (poses to np.allclose tolerance)."""
        a, b = self.instance_ids, other.instance_ids
        if not np.array_equal(a, b):
            return False
        return (
            np.array_equal(self.shape[a], other.shape[b])
            and np.array_equal(self.color[a], other.color[b])
            and np.allclose(self.pose[a], other.pose[b])
            and np.array_equal(_live_edges(self.edges), _live_edges(other.edges))
        )


def _live_edges(edges: np.ndarray) -> np.ndarray:
    live = edges[:, edges[0] > 0]
    order = np.lexsort(live[::-1])
    return live[:, order]
