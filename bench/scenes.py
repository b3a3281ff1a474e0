"""Benchmark inputs: a deterministic 73-brick vehicle body, RC-8 scenes, and rendered expert steps.

The vehicle is built on the lattice from catalog plates and bricks (x is the length, 16 studs; z the
width, 6 studs; +y up) with no interpenetration, one connected component, and side connections on
two brackets (grille and tail panel with lights). Every brick is added with the static collision
check on, so a change that made two bricks overlap fails loudly here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_y, transform
from common.bricks.shape import Polarity
from common.data.rc import RCConfig, sample_rc_scene
from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Step, run_episode
from common.rollout.policy import ExpertPolicy
from common.scene.edits import mating_poses
from common.scene.scene import Scene

VEHICLE_BRICKS = 73

BODY, TRIM, CHASSIS, GLASS, LIGHT, TAIL = 4, 15, 0, 47, 46, 36
"""LDraw colour codes: red body, white trim, black chassis, trans-clear glass, lights."""


class _Builder:
    def __init__(self) -> None:
        self.scene = Scene()

    def put(self, name: str, color: int, x: float, top: float, z: float, quarter: int = 0) -> int:
        """A part turned `quarter` times about +y, its top face at y=top, centred on (x, z)."""
        pose = transform(rot_y(quarter), np.array([x, top, z], dtype=np.float64))
        return self.scene.add(shape_by_name(name), color, pose)

    def mate(self, name: str, color: int, target: int, target_snap: int, roll: int = 0) -> int:
        """A part mated by its first anti-stud onto a target snap (any axis); roll picks one of 4."""
        shape = shape_by_name(name)
        own = next(s.index for s in shape.snaps if s.polarity == Polarity.ANTI_STUD)
        inst = self.scene[target]
        frame = inst.pose @ inst.shape.snaps[target_snap].frame
        return self.scene.add(shape, color, mating_poses(shape, own, frame, np.eye(4))[roll])


def vehicle_scene() -> Scene:
    """The 73-brick vehicle body (deterministic; about 30 ms to build)."""
    b = _Builder()
    # Layer 0, y 0..8: chassis, two 2x8 plates in each of three rows.
    for x in (-80, 80):
        for z in (-40, 0, 40):
            b.put("plate_2x8", CHASSIS, x, 8, z)
    # Under the chassis, y -24..0: axle blocks and bumpers.
    for x in (-110, 110):
        for z in (-40, 40):
            b.put("brick_1x2", CHASSIS, x, 0, z, 1)
    for x in (-150, 150):
        b.put("brick_1x4", CHASSIS, x, 0, 0, 1)
    # Layer 1, y 8..16: cross plates tying the chassis halves together.
    for x in (-120, -80, -40, 0, 40, 80, 120):
        b.put("plate_2x6", CHASSIS, x, 16, 0, 1)
    for x in (-150, 150):
        b.put("plate_1x6", CHASSIS, x, 16, 0, 1)
    # Layer 2, y 16..40: lower body ring.
    for x in (-80, 80):
        for z in (-50, 50):
            b.put("brick_1x8", BODY, x, 40, z)
    for x in (-150, 150):
        b.put("brick_1x4", BODY, x, 40, 0, 1)
    # Layer 3, y 40..64: the next course, joints staggered against layer 2.
    for x in (-150, 150):
        b.put("brick_1x6", BODY, x, 64, 0, 1)
    b.put("brick_1x8", BODY, -60, 64, 50)
    b.put("brick_1x6", BODY, 80, 64, 50)
    b.put("brick_1x6", BODY, -80, 64, -50)
    b.put("brick_1x8", BODY, 60, 64, -50)
    # Cabin interior on the floor (y 16): two seats with backs and cushions, and a dashboard.
    for x in (-60, 0):
        b.put("brick_2x4", TRIM, x, 40, 0, 1)
        b.put("brick_1x4", TRIM, x - 10, 64, 0, 1)
        b.put("plate_1x4", BODY, x + 10, 48, 0, 1)
    b.put("brick_1x4", CHASSIS, 30, 40, 0, 1)
    b.put("plate_1x4", CHASSIS, 30, 48, 0, 1)
    # Layer 4, y 64..72: deck: trunk lid, cabin side rails, hood.
    b.put("plate_2x6", BODY, -140, 72, 0, 1)
    b.put("plate_1x6", BODY, -110, 72, 0, 1)
    for z in (-50, 50):
        b.put("plate_1x6", TRIM, -40, 72, z)
    b.put("plate_1x6", BODY, 30, 72, 0, 1)
    for x in (60, 100, 140):
        b.put("plate_2x6", BODY, x, 72, 0, 1)
    # Layer 5, y 72..96: cabin walls, rear wall, windscreen.
    for z in (-50, 50):
        b.put("brick_1x6", GLASS, -40, 96, z)
    b.put("brick_1x6", BODY, -110, 96, 0, 1)
    b.put("brick_1x6", GLASS, 30, 96, 0, 1)
    # Fenders on the hood (RC wing parts).
    b.put("wing_2x3_right", BODY, 90, 80, 40, 1)
    b.put("wing_2x3_right", BODY, 90, 80, -40, 3)
    # Front: a bracket on the hood with a grille on its side studs and two headlights on the grille.
    front = b.put("bracket_1x2_1x4", TRIM, 150, 80, 0, 3)
    grille = b.mate("plate_1x4", TRIM, front, 2, roll=1)
    for s in (0, 3):
        b.mate("plate_1x1", LIGHT, grille, s)
    # Rear: the same, turned to face -x, with a tail panel and two clip lights.
    rear = b.put("bracket_1x2_1x4", TRIM, -150, 80, 0, 1)
    panel = b.mate("plate_1x4", TRIM, rear, 2, roll=1)
    for s in (0, 3):
        b.mate("plate_1x1_clip", TAIL, panel, s, roll=2)
    # Spoiler on the rear wall (RC wing 3x6).
    b.put("wing_3x6_right", BODY, -130, 104, 0, 2)
    # Layer 6, y 96..104: roof over walls and windscreen.
    b.put("plate_4x6", BODY, -60, 104, 0, 1)
    b.put("plate_2x6", BODY, 0, 104, 0, 1)
    b.put("plate_1x6", BODY, 30, 104, 0, 1)
    # Layer 7: roof trim, side wings and a light bar on a cut plate.
    b.put("plate_2x6", TRIM, -40, 112, 0)
    b.put("wing_2x4_left", TRIM, -60, 112, 40, 1)
    b.put("wing_2x4_left", TRIM, -60, 112, -40, 3)
    b.put("plate_3x3_cut", TRIM, -10, 120, 10, 2)
    b.put("plate_1x1_clip", LIGHT, -30, 128, 30, 2)
    b.put("plate_2x2", TRIM, 20, 112, -40)
    scene = b.scene
    if len(scene) != VEHICLE_BRICKS:
        raise AssertionError(f"vehicle has {len(scene)} bricks, expected {VEHICLE_BRICKS}")
    if len(scene.components()) != 1:
        raise AssertionError(f"vehicle is not one connected body: {scene.components()}")
    return scene


def rc8_scenes(count: int, seed: int = 0) -> list[Scene]:
    """`count` RC-8 scenes (LTRON's six parts, 8 bricks each) from the RC sampler, deterministic by seed."""
    rng = np.random.default_rng(seed)
    return [sample_rc_scene(RCConfig(bricks=8), rng) for _ in range(count)]


def rendered_steps(count: int, dataset: str = "rc-4", **options: Any) -> list[Step]:
    """`count` expert steps of test episodes, rendered (EGL); RC-4 recoloured by default."""
    if dataset == "rc-4" and not options:
        options = {"selective_modification": True}
    env = BreakAndMakeEnv(dataset=dataset, split="test", **options)
    steps: list[Step] = []
    seed = 0
    while len(steps) < count:
        steps += run_episode(env, ExpertPolicy(), seed=seed, index=seed, episode_id=seed)
        seed += 1
    env.close()
    return steps[:count]
