"""Label building blocks: equally good options, indexed snap maps, and the label constructors."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common.bricks.shape import BrickShape
from common.env.cursor import SnapPixels
from common.env.spaces import Mode, blank_action
from common.expert.state import ExpertLabel, ExpertState
from common.metrics.matching import poses_match

BACKGROUND = (0, 0)
"""Release target of an assemble that lifts the brick off (a release on the background)."""


@dataclass(frozen=True)
class Option:
    """One equally good cursor action: mode, button, click snap, release snap (or BACKGROUND), parameter."""

    mode: Mode
    button: int
    click: tuple[int, int]
    release: tuple[int, int] | None = None
    param: int = 0


class SnapMaps:
    """One state's snap maps, lazily indexed by polarity (+1 studs, -1 anti-studs)."""

    def __init__(self, state: ExpertState) -> None:
        self._scene = state.scene
        self._raw = {1: state.pos_snaps, -1: state.neg_snaps}
        self._index: dict[int, SnapPixels] = {}

    def __getitem__(self, polarity: int) -> SnapPixels:
        if polarity not in self._index:
            self._index[polarity] = SnapPixels(self._raw[polarity])
        return self._index[polarity]

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the maps."""
        h, w = self._raw[1].shape[:2]
        return h, w

    def visible(self, instance: int, snap: int) -> bool:
        """Whether the map of the snap's polarity draws any pixel of it."""
        polarity = int(self._scene[instance].shape.snaps[snap].polarity)
        return self[polarity].visible(instance, snap)

    def background(self, polarity: int) -> np.ndarray:
        """(H, W) bool: the pixels where the map of this polarity shows no snap."""
        mask: np.ndarray = self._raw[polarity][..., 0] == 0
        return mask


class LabelBuilder:
    """Turns options into labels (terminate, simple, cursor), drawing among equal options with rng."""

    def __init__(self, maps: SnapMaps, rng: np.random.Generator) -> None:
        self.maps = maps
        self.rng = rng

    def _empty_mask(self) -> np.ndarray:
        return np.zeros(self.maps.shape, dtype=bool)

    def terminate(self, reason: str) -> ExpertLabel:
        """TERMINATE EARLY: an invalid label that says why."""
        return ExpertLabel(False, "terminate", blank_action(), self._empty_mask(), self._empty_mask(), reason)

    def simple(self, mode: Mode, reason: str = "", **fields: Any) -> ExpertLabel:
        """A label without cursor (push, pop, phase, done, insert)."""
        action = blank_action(mode, **fields)
        return ExpertLabel(True, mode.name.lower(), action, self._empty_mask(), self._empty_mask(), reason)

    def cursor(self, options: list[Option], reason: str) -> ExpertLabel:
        """A cursor label: one option drawn at random, masks the union of the equally good ones."""
        primary = options[int(self.rng.integers(len(options)))]
        same = [
            o for o in options if (o.mode, o.button, o.param) == (primary.mode, primary.button, primary.param)
        ]
        click_polarity = 1 if primary.button == 1 else -1
        click_mask = self.maps[click_polarity].mask(sorted({o.click for o in same}))
        release_mask = self._empty_mask()
        releases = sorted({o.release for o in same if o.click == primary.click and o.release is not None})
        if primary.release == BACKGROUND:
            release_mask = self.maps.background(-click_polarity)
        elif releases:
            release_mask = self.maps[-click_polarity].mask(releases)
        click_pixels = self.maps[click_polarity].pixels(*primary.click)
        action = blank_action(primary.mode, button=primary.button)
        action["click"] = click_pixels[int(self.rng.integers(len(click_pixels)))].astype(np.int64)
        if primary.release is not None:
            if primary.release == BACKGROUND:
                release_pixels = np.argwhere(release_mask)
            else:
                release_pixels = self.maps[-click_polarity].pixels(*primary.release)
            action["release"] = release_pixels[int(self.rng.integers(len(release_pixels)))].astype(np.int64)
        if primary.mode == Mode.ROTATE:
            action["rotation"] = primary.param
        elif primary.mode == Mode.TRANSLATE:
            action["translation"] = primary.param
        return ExpertLabel(True, primary.mode.name.lower(), action, click_mask, release_mask, reason)


def equivalent_snaps(shape: BrickShape, snap: int) -> list[int]:
    """Snaps that play the role of `snap` when the shape sits in a symmetric equivalent of a pose."""
    target = shape.snaps[snap]
    found: list[int] = []
    for sym in shape.symmetry_rotations:
        position, axis = sym.T @ target.position, sym.T @ target.axis
        close = (np.abs(shape.snap_positions - position).max(axis=1) < 1e-6) & (
            np.abs(shape.snap_axes - axis).max(axis=1) < 1e-6
        )
        found.extend(int(i) for i in np.flatnonzero(close & (shape.snap_polarities == target.polarity)))
    return sorted(set(found))


def orientation_ok(class_id: int, pose: np.ndarray, desired: np.ndarray) -> bool:
    """Whether a pose has the desired orientation, modulo the shape's symmetries."""
    probe = desired.copy()
    probe[:3, 3] = pose[:3, 3]
    return poses_match(class_id, pose, probe)
