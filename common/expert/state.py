"""ExpertState and ExpertLabel: what the expert reads from an env, and what it answers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Phase
from common.env.state import EnvState
from common.render.camera import Camera
from common.scene.assembly import Assembly
from common.scene.scene import Scene


@dataclass(frozen=True, eq=False)
class ExpertState:
    """Everything the expert needs; any state, including ones a learner reached.

    Attributes:
        scene: the current scene (read, never changed).
        stack: assemblies of the instruction stack, bottom first.
        target: the make-phase goal once the stack is empty (recoloured for selective modification).
        phase: break or make.
        pos_snaps, neg_snaps: the snap maps of the observation the agent sees (clicks read these).
        axis_frame: the camera-aligned frame rotate and translate act in.
        colors: the insert palette (LDraw codes).
        recolor: (from, to) LDraw codes applied to stack assemblies in the make phase, or None.
        camera: the camera the snap maps are drawn with, or None (the expert then cannot predict
            which connection points a later state will show, and removes bricks plainly top-down).
    """

    scene: Scene
    stack: list[Assembly]
    target: Assembly
    phase: Phase
    pos_snaps: np.ndarray
    neg_snaps: np.ndarray
    axis_frame: np.ndarray
    colors: tuple[int, ...]
    recolor: tuple[int, int] | None = None
    camera: Camera | None = None

    @classmethod
    def from_env(cls, env: BreakAndMakeEnv) -> ExpertState:
        """The state of a (reset) BreakAndMakeEnv."""
        return cls.from_env_state(env.state())

    @classmethod
    def from_env_state(cls, state: EnvState) -> ExpertState:
        """The expert's view of an env snapshot (`BreakAndMakeEnv.state`)."""
        return cls(
            scene=state.scene,
            stack=list(state.stack),
            target=state.target,
            phase=state.phase,
            pos_snaps=state.pos_snaps,
            neg_snaps=state.neg_snaps,
            axis_frame=state.camera.axis_frame(),
            colors=state.colors,
            recolor=state.recolor_codes,
            camera=state.camera,
        )


@dataclass(frozen=True, eq=False)
class ExpertLabel:
    """The expert's answer for one state.

    Attributes:
        valid: False when the state is beyond recovery (TERMINATE EARLY); nothing else is meaningful.
        kind: the primitive's name (e.g. "disassemble", "push") or "terminate".
        action: one full env action, drawn at random among the equally good ones.
        click_mask: (H, W) bool, every pixel that would be an equally correct click for this mode,
            button and parameter (the union of the snaps' pixels).
        release_mask: (H, W) bool, every equally correct release for the drawn click.
        reason: why the expert gave up, or a short note of what it plans.
    """

    valid: bool
    kind: str
    action: dict[str, Any]
    click_mask: np.ndarray
    release_mask: np.ndarray
    reason: str = ""
