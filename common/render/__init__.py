"""Rendering: the observation camera (pure numpy) and the pyrender/EGL colour + snap-map renderer.

``import common.render`` and ``import common.render.camera`` need no GL; the renderer names below are
imported from `common.render.renderer` on first use, which is when pyrender (EGL) is loaded.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from common.render.camera import Camera
from common.render.protocol import RenderOutput, SceneRenderer

if TYPE_CHECKING:
    from common.render.renderer import Renderer, probe, render_view

__all__ = ["Camera", "RenderOutput", "Renderer", "SceneRenderer", "probe", "render_view"]

_LAZY = {"Renderer", "probe", "render_view"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        from common.render import renderer

        return getattr(renderer, name)
    raise AttributeError(f"module 'common.render' has no attribute {name!r}")
