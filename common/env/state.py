"""EnvState: the public snapshot of a Break-and-Make env that the expert, rollouts and loggers read."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.env.spaces import Phase
from common.render.camera import Camera
from common.scene.assembly import Assembly
from common.scene.scene import Scene


@dataclass(frozen=True, eq=False)
class EnvState:
    """What an env is after reset() or step(), without reaching into its private fields.

    The scene is the env's live `Scene`, not a copy (copying rebuilds its collision world on every
    step): read it, never change it, and call `Scene.copy` to keep it past the next step. Everything
    else is immutable or read-only.

    Attributes:
        scene: the current scene.
        stack: the instruction stack's assemblies, bottom first.
        target: the make-phase goal (the initial assembly, recoloured for selective modification).
        initial: the assembly the episode started from.
        phase: break or make.
        pos_snaps, neg_snaps: (H, W, 2) read-only snap maps of the current observation (what clicks read).
        camera: the camera of the current observation (jiggled under camera motion).
        colors: the insert palette (LDraw codes); the insert action's `color` indexes it.
        recolor: (from, to) palette indices of selective modification, or None.
        steps: steps taken in this episode.
        scene_index: the dataset index of the scene (-1 for a scene given to reset).
        ended: the episode terminated or truncated (step() then raises until reset()).
    """

    scene: Scene
    stack: tuple[Assembly, ...]
    target: Assembly
    initial: Assembly
    phase: Phase
    pos_snaps: np.ndarray
    neg_snaps: np.ndarray
    camera: Camera
    colors: tuple[int, ...]
    recolor: tuple[int, int] | None
    steps: int
    scene_index: int
    ended: bool

    @property
    def recolor_codes(self) -> tuple[int, int] | None:
        """(from, to) LDraw codes of selective modification, or None."""
        if self.recolor is None:
            return None
        return self.colors[self.recolor[0]], self.colors[self.recolor[1]]
