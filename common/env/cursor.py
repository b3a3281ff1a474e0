"""Cursor helpers: where a connection point is drawn in the snap maps, and the button that reaches it."""

from __future__ import annotations

import numpy as np

from common.bricks.shape import Polarity


def snap_pixels(snap_map: np.ndarray, instance: int, snap: int) -> np.ndarray:
    """(N, 2) (row, col) pixels where a snap map holds (instance, snap); empty when not drawn."""
    hit = (snap_map[..., 0] == instance) & (snap_map[..., 1] == snap)
    return np.argwhere(hit)


def snap_mask(snap_map: np.ndarray, instance: int, snap: int) -> np.ndarray:
    """(H, W) bool mask of the pixels showing (instance, snap)."""
    return (snap_map[..., 0] == instance) & (snap_map[..., 1] == snap)


def click_button(polarity: Polarity | int) -> int:
    """The button that makes a click read the map of this polarity (1: studs, 0: anti-studs)."""
    return 1 if int(polarity) == Polarity.STUD else 0


class SnapPixels:
    """Index of one snap map: which pixels show each (instance, snap), built in one pass.

    Looking up every snap of a scene with snap_pixels would scan the map once per snap; the expert
    asks about dozens of snaps per label, so it indexes the map once instead.
    """

    def __init__(self, snap_map: np.ndarray) -> None:
        self.shape = snap_map.shape[:2]
        flat = snap_map.reshape(-1, 2).astype(np.int64)
        drawn = np.flatnonzero(flat[:, 0] > 0)
        keys = flat[drawn, 0] * 65536 + flat[drawn, 1]
        order = np.argsort(keys, kind="stable")
        self._keys, self._pixels = keys[order], drawn[order]
        self._unique, self._starts = np.unique(self._keys, return_index=True)

    def _slice(self, instance: int, snap: int) -> np.ndarray:
        key = instance * 65536 + snap
        i = int(np.searchsorted(self._unique, key))
        if i == len(self._unique) or self._unique[i] != key:
            return self._pixels[:0]
        end = self._starts[i + 1] if i + 1 < len(self._starts) else len(self._pixels)
        return self._pixels[self._starts[i] : end]

    def visible(self, instance: int, snap: int) -> bool:
        """Whether any pixel shows the snap."""
        return len(self._slice(instance, snap)) > 0

    def pixels(self, instance: int, snap: int) -> np.ndarray:
        """(N, 2) (row, col) pixels showing the snap."""
        flat = self._slice(instance, snap)
        return np.stack(np.unravel_index(flat, self.shape), axis=1)

    def mask(self, snaps: list[tuple[int, int]]) -> np.ndarray:
        """(H, W) bool union of the pixels of several snaps."""
        out = np.zeros(self.shape[0] * self.shape[1], dtype=bool)
        for instance, snap in snaps:
            out[self._slice(instance, snap)] = True
        return out.reshape(self.shape)
