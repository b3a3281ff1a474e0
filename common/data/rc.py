"""RC-k random construction: k bricks attached one by one through free compatible snaps, LTRON-style."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from common.bricks.catalog import RC_SHAPES, shape_by_name
from common.bricks.colors import RC_COLORS, color
from common.bricks.shape import BrickShape, Polarity
from common.errors import InstructioNetError
from common.scene.edits import mating_poses
from common.scene.scene import Scene, world_bounds


class GenerationError(InstructioNetError, RuntimeError):
    """A generator could not build a valid scene within its attempt budget."""


@dataclass(frozen=True)
class RCConfig:
    """Parameters of one RC-k dataset.

    Attributes:
        bricks: exactly this many bricks per scene (RC-k).
        shapes: catalog names to draw from (default: LTRON's six RC parts).
        colors: LDraw colour codes to draw from (default: LTRON's six RC colours).
        tries_per_shape: random (new snap, scene snap) pairs tried before the shape is resampled.
        place_on_top: reject placements whose centre is lower than the brick they attach to.
        max_attempts: shape draws per brick before GenerationError.
    """

    bricks: int
    shapes: tuple[str, ...] = RC_SHAPES
    colors: tuple[int, ...] = RC_COLORS
    tries_per_shape: int = 20
    place_on_top: bool = True
    max_attempts: int = 200

    def __post_init__(self) -> None:
        for name in ("bricks", "tries_per_shape", "max_attempts"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if not self.shapes or not self.colors:
            raise ValueError("shapes and colors must be non-empty")
        try:
            for name in self.shapes:
                shape_by_name(name)
            for code in self.colors:
                color(code)
        except InstructioNetError as exc:
            raise ValueError(f"invalid RCConfig: {exc}") from exc


@functools.lru_cache(maxsize=4096)
def _snaps_of(shape: BrickShape, polarity: int) -> tuple[int, ...]:
    """The shape's snaps of one polarity (cached: every attachment try of every scene asks)."""
    return tuple(np.flatnonzero(shape.snap_polarities == polarity).tolist())


def _free_snaps(scene: Scene, polarity: int) -> list[tuple[int, int]]:
    mated = scene.connections.is_connected
    return [
        (inst.id, snap)
        for inst in scene.instances()
        for snap in _snaps_of(inst.shape, polarity)
        if not mated(inst.id, snap)
    ]


def _try_attach(
    scene: Scene, shape: BrickShape, cfg: RCConfig, rng: np.random.Generator
) -> np.ndarray | None:
    """A random valid pose attaching shape to the scene, or None after cfg.tries_per_shape pairs."""
    pairs: list[tuple[list[tuple[int, int]], tuple[int, ...]]] = []
    for polarity in (Polarity.STUD, Polarity.ANTI_STUD):
        scene_snaps = _free_snaps(scene, -polarity)
        new_snaps = _snaps_of(shape, int(polarity))
        if scene_snaps and new_snaps:
            pairs.append((scene_snaps, new_snaps))
    total = sum(len(s) * len(n) for s, n in pairs)
    if total == 0:
        return None
    for _ in range(cfg.tries_per_shape):
        pick = int(rng.integers(total))
        for scene_snaps, new_snaps in pairs:
            block = len(scene_snaps) * len(new_snaps)
            if pick < block:
                break
            pick -= block
        target_id, target_snap = scene_snaps[pick // len(new_snaps)]
        new_snap = new_snaps[pick % len(new_snaps)]
        target = scene[target_id]
        frame = target.pose @ target.shape.snaps[target_snap].frame
        survivors = []
        target_height = (target.bounds[0, 1] + target.bounds[1, 1]) / 2.0
        for pose in mating_poses(shape, new_snap, frame, np.eye(4)):
            if cfg.place_on_top:
                bounds = world_bounds(shape, pose)
                if (bounds[0, 1] + bounds[1, 1]) / 2.0 < target_height:
                    continue
            # Insertion must be possible along the mating snap: the destination sweep is free.
            if scene.collision.slide_hit(shape, pose, new_snap) is None:
                survivors.append(pose)
        if survivors:
            return survivors[int(rng.integers(len(survivors)))]
    return None


def sample_rc_scene(cfg: RCConfig, rng: np.random.Generator) -> Scene:
    """One RC-k scene: the first brick upright at the origin, each later one attached to a free snap.

    Every scene has exactly cfg.bricks bricks, no interpenetration, and one connected component;
    each brick could be inserted along its mating snap when it was placed, so removing bricks in
    reverse order always satisfies the motion rule.
    """
    scene = Scene()
    shapes = [shape_by_name(n) for n in cfg.shapes]
    scene.add(shapes[int(rng.integers(len(shapes)))], int(rng.choice(cfg.colors)), np.eye(4))
    while len(scene) < cfg.bricks:
        for _ in range(cfg.max_attempts):
            shape = shapes[int(rng.integers(len(shapes)))]
            pose = _try_attach(scene, shape, cfg, rng)
            if pose is not None:
                scene.add(shape, int(rng.choice(cfg.colors)), pose, check_collision=False)
                break
        else:
            raise GenerationError(
                f"could not attach brick {len(scene) + 1} after {cfg.max_attempts} shape draws"
            )
    return scene
