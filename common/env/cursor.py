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
