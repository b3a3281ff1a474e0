"""What the env needs of a renderer: `SceneRenderer` and the `RenderOutput` it returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from common.render.camera import Camera
from common.scene.scene import Scene


@dataclass(frozen=True, eq=False)
class RenderOutput:
    """One observation's pixels. Arrays are read-only: the renderer may hand the same object out again.

    Attributes:
        image: (H, W, 3) uint8 colour image.
        pos_snaps: (H, W, 2) int32 (instance id, snap id) of the stud (+) snap drawn at each pixel;
            (0, 0) where there is none.
        neg_snaps: (H, W, 2) int32, the same for anti-stud (-) snaps.
    """

    image: np.ndarray
    pos_snaps: np.ndarray
    neg_snaps: np.ndarray


class SceneRenderer(Protocol):
    """Draws a scene at a fixed size: `common.render.renderer.Renderer` (EGL), or a fake in tests."""

    width: int
    height: int

    def render(self, scene: Scene, camera: Camera) -> RenderOutput:
        """Colour image and both snap maps of `scene` seen by `camera` (at this renderer's size)."""
        ...

    def close(self) -> None:
        """Release what the renderer holds; rendering afterwards is an error."""
        ...
