"""Action and observation spaces of the Break-and-Make env, and the meaning of each action index."""

from __future__ import annotations

from enum import IntEnum

import numpy as np
from gymnasium import spaces

from common.bricks.rotations import ORTHOGONAL_ROTATIONS
from common.scene.edits import TRANSLATE_DISTANCES
from common.scene.scene import WORLD_LIMIT


class Mode(IntEnum):
    """Action primitives (paper section 3.1 plus the instruction stack)."""

    ROTATE = 0
    TRANSLATE = 1
    INSERT = 2
    ASSEMBLE = 3
    DISASSEMBLE = 4
    PUSH = 5
    POP = 6
    PHASE = 7
    DONE = 8


class Phase(IntEnum):
    """Episode phase."""

    BREAK = 0
    MAKE = 1


NUM_ROTATIONS = len(ORTHOGONAL_ROTATIONS)
"""Rotation index r selects ORTHOGONAL_ROTATIONS[r] in the camera-aligned frame; 0 is the identity."""
NUM_TRANSLATIONS = 3 * 2 * len(TRANSLATE_DISTANCES)
"""Translation index t: axis t // 10 of the camera-aligned frame, sign + if t % 10 < 5, distance t % 5."""
MAX_SNAP_ID = 1023
MAX_COLOR_CODE = 10_000


def translation(index: int) -> tuple[int, float]:
    """(axis, signed distance) of a translation index."""
    axis, rest = divmod(index, 2 * len(TRANSLATE_DISTANCES))
    sign = 1.0 if rest < len(TRANSLATE_DISTANCES) else -1.0
    return axis, sign * TRANSLATE_DISTANCES[rest % len(TRANSLATE_DISTANCES)]


def translation_index(axis: int, distance: float) -> int:
    """Inverse of translation()."""
    rest = TRANSLATE_DISTANCES.index(abs(distance)) + (0 if distance > 0 else len(TRANSLATE_DISTANCES))
    return axis * 2 * len(TRANSLATE_DISTANCES) + rest


def action_space(height: int, width: int, num_shapes: int, num_colors: int) -> spaces.Dict:
    """One Dict space for every primitive; each mode reads only the keys it needs.

    Keys: mode, rotation, translation, shape (class id, 0 = none), color (palette index), button
    (1: click the stud map and release on the anti-stud map; 0: the reverse), click and release
    ((row, col) pixels).
    """
    return spaces.Dict(
        {
            "mode": spaces.Discrete(len(Mode)),
            "rotation": spaces.Discrete(NUM_ROTATIONS),
            "translation": spaces.Discrete(NUM_TRANSLATIONS),
            "shape": spaces.Discrete(num_shapes + 1),
            "color": spaces.Discrete(num_colors),
            "button": spaces.Discrete(2),
            "click": spaces.MultiDiscrete([height, width]),
            "release": spaces.MultiDiscrete([height, width]),
        }
    )


def assembly_space(max_instances: int, max_edges: int, max_class_id: int) -> spaces.Dict:
    """Fixed-size Assembly record (see common.scene.assembly.Assembly.padded)."""
    n = max_instances + 1
    return spaces.Dict(
        {
            "shape": spaces.Box(0, max_class_id, (n,), np.int64),
            "color": spaces.Box(0, MAX_COLOR_CODE, (n,), np.int64),
            "pose": spaces.Box(-2 * WORLD_LIMIT, 2 * WORLD_LIMIT, (n, 4, 4), np.float64),
            "edges": spaces.Box(0, max(MAX_SNAP_ID, max_instances), (4, max_edges), np.int64),
        }
    )


def observation_space(
    height: int,
    width: int,
    *,
    snap_maps: bool,
    assemblies: bool,
    recolor_colors: int | None,
    max_instances: int,
    max_edges: int,
    max_class_id: int,
) -> spaces.Dict:
    """image, target_image (top of the instruction stack), phase, and the optional parts."""
    image = spaces.Box(0, 255, (height, width, 3), np.uint8)
    obs: dict[str, spaces.Space] = {"image": image, "target_image": image, "phase": spaces.Discrete(2)}
    if snap_maps:
        snap_map = spaces.Box(0, max(MAX_SNAP_ID, max_instances), (height, width, 2), np.int32)
        obs["pos_snaps"] = snap_map
        obs["neg_snaps"] = snap_map
    if recolor_colors is not None:
        obs["recolor"] = spaces.MultiDiscrete([recolor_colors, recolor_colors])
    if assemblies:
        for key in ("assembly", "target_assembly", "initial_assembly"):
            obs[key] = assembly_space(max_instances, max_edges, max_class_id)
    return spaces.Dict(obs)
