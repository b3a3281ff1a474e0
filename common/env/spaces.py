"""Action and observation spaces of the Break-and-Make env, and the meaning of each action index."""

from __future__ import annotations

from collections.abc import Mapping
from enum import IntEnum, StrEnum
from typing import Any

import numpy as np
from gymnasium import spaces

from common.bricks.rotations import ORTHOGONAL_ROTATIONS
from common.scene.edits import TRANSLATE_DISTANCES
from common.scene.scene import WORLD_LIMIT
from common.wire.labels import (
    BUTTONS,
    MODE_KEYS,
    Mode,
)  # on the wire's floor (the replay reads labels); re-exported


class Phase(IntEnum):
    """Episode phase."""

    BREAK = 0
    MAKE = 1


class Code(StrEnum):
    """`info["code"]` of a reset or step: "ok", or why the action failed (the scene is then unchanged)."""

    OK = "ok"
    RESET = "reset"
    BAD_ACTION = "bad_action"
    """Malformed: unknown key, missing field, wrong type, out-of-range index or pixel outside the image."""
    NO_SNAP = "no_snap"
    """The click or release pixel shows no connection point of the button's polarity."""
    EMPTY_STACK = "empty_stack"
    WRONG_PHASE = "wrong_phase"
    FULL = "full"
    """The scene already holds max_instances bricks."""
    # Edit failures (common.scene.edits), passed through unchanged.
    BAD_ARGUMENT = "bad_argument"
    BAD_SNAP = "bad_snap"
    NO_INSTANCE = "no_instance"
    BLOCKED = "blocked"
    """The brick cannot slide off the clicked snap (LTRON's motion rule)."""
    COLLISION = "collision"
    INCOMPATIBLE = "incompatible"
    SELF = "self"
    OUT_OF_WORLD = "out_of_world"


NUM_ROTATIONS = len(ORTHOGONAL_ROTATIONS)
"""Rotation index r selects ORTHOGONAL_ROTATIONS[r] in the camera-aligned frame; 0 is the identity."""
NUM_TRANSLATIONS = 3 * 2 * len(TRANSLATE_DISTANCES)
"""Translation index t: axis t // 10 of the camera-aligned frame, sign + if t % 10 < 5, distance t % 5."""
MAX_SNAP_ID = 1023
MAX_COLOR_CODE = 10_000

ACTION_KEYS = ("mode", "rotation", "translation", "shape", "color", "button", "click", "release")


class BadAction(ValueError):
    """A malformed action; the env reports it as `bad_action` with this message and changes nothing."""


def blank_action(mode: Mode = Mode.ROTATE, **fields: Any) -> dict[str, Any]:
    """A full env action: every field at its neutral value (pixels (0, 0), button 1), then `fields`."""
    action: dict[str, Any] = {
        "mode": int(mode), "rotation": 0, "translation": 0, "shape": 0, "color": 0, "button": 1,
        "click": np.zeros(2, np.int64), "release": np.zeros(2, np.int64),
    }  # fmt: skip
    action.update(fields)
    return action


def integer(name: str, value: Any) -> int:
    """An action field as int: Python or numpy integers (0-d arrays too); refuses bools, floats, strings."""
    if isinstance(value, np.ndarray) and value.shape == ():
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise BadAction(f"{name} must be an integer, got {value!r} ({type(value).__name__})")
    return int(value)


def pixel(name: str, value: Any, height: int, width: int) -> tuple[int, int]:
    """A (row, col) action field inside an H x W image."""
    array = np.asarray(value)
    if array.shape != (2,) or not np.issubdtype(array.dtype, np.integer):
        raise BadAction(f"{name} must be two integers (row, col), got {value!r}")
    row, col = int(array[0]), int(array[1])
    if not (0 <= row < height and 0 <= col < width):
        raise BadAction(f"{name} ({row}, {col}) is outside the {height}x{width} image")
    return row, col


def action_mode(action: Mapping[str, Any]) -> Mode:
    """The mode of a well-formed action; raises BadAction naming what is wrong."""
    if not isinstance(action, Mapping):
        raise BadAction(f"an action is a dict of {', '.join(ACTION_KEYS)}, got {type(action).__name__}")
    unknown = sorted(str(k) for k in action if k not in ACTION_KEYS)
    if unknown:
        raise BadAction(f"unknown action key(s) {unknown}; valid keys: {', '.join(ACTION_KEYS)}")
    if "mode" not in action:
        raise BadAction("the action has no 'mode'")
    value = integer("mode", action["mode"])
    if not 0 <= value < len(Mode):
        raise BadAction(f"mode must be 0..{len(Mode) - 1}, got {value}")
    mode = Mode(value)
    missing = [key for key in MODE_KEYS[mode] if key not in action]
    if missing:
        raise BadAction(f"{mode.name.lower()} needs {', '.join(missing)}")
    return mode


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
            "button": spaces.Discrete(BUTTONS),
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
