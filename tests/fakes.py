"""Shared test doubles and scenes: a renderer without EGL (the numpy snap-map rasteriser), a small tower."""

from __future__ import annotations

import numpy as np

from common.bricks.catalog import shape_by_name
from common.bricks.colors import color
from common.bricks.rotations import transform
from common.render.camera import Camera
from common.render.meshes import BACKGROUND_RGB, instance_geometry
from common.render.protocol import RenderOutput
from common.render.snapmap import mated_snaps, snap_maps
from common.scene.scene import Scene


class FakeRenderer:
    """A `SceneRenderer` with the real snap maps and a cheap colour image, no GL.

    The snap maps are exactly what `Renderer` draws without occlusion (the same rasteriser, mated
    snaps under free ones), so env and expert logic, which read only the snap maps, behave as with the
    real renderer. The image paints every snap pixel in its brick's colour over the background: it
    changes whenever the scene or the camera does, which is all that image-comparing tests need.
    """

    def __init__(self, width: int = 128, height: int = 128) -> None:
        self.width = width
        self.height = height
        self.frames = 0
        self.closed = False

    def render(self, scene: Scene, camera: Camera) -> RenderOutput:
        """Colour image and both snap maps of `scene` through `camera` (at this renderer's size)."""
        if self.closed:
            raise RuntimeError("FakeRenderer is closed")
        self.frames += 1
        camera = camera.with_size(self.width, self.height)
        positions, polarities, labels, colours = [], [], [], {}
        for inst in scene:
            geo = instance_geometry(inst.shape, inst.color, inst.pose)
            positions.append(geo.snap_positions)
            polarities.append(geo.snap_polarities)
            labels.append(np.stack([np.full(len(geo.snap_ids), inst.id), geo.snap_ids], axis=1))
            colours[inst.id] = color(inst.color).rgb
        image = np.empty((self.height, self.width, 3), np.uint8)
        image[:] = BACKGROUND_RGB
        if not positions:
            empty = np.zeros((self.height, self.width, 2), np.int32)
            return _frozen(image, empty, empty.copy())
        snap_labels = np.concatenate(labels).astype(np.int32)
        pos, neg = snap_maps(
            camera,
            np.concatenate(positions),
            np.concatenate(polarities),
            snap_labels,
            mated=mated_snaps(scene, snap_labels),
        )
        for snap_map in (neg, pos):  # studs over anti-studs, as a view from above would show
            for instance, rgb in colours.items():
                image[snap_map[..., 0] == instance] = rgb
        return _frozen(image, pos, neg)

    def close(self) -> None:
        """Mark closed (rendering afterwards raises, as the real renderer's would)."""
        self.closed = True


def _frozen(image: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> RenderOutput:
    """Read-only arrays, as RenderOutput promises."""
    for array in (image, pos, neg):
        array.setflags(write=False)
    return RenderOutput(image, pos, neg)


def tower() -> Scene:
    """A red 2x4 brick with a blue 2x4 brick stacked on it (ids 1 and 2)."""
    scene = Scene()
    brick = shape_by_name("brick_2x4")
    scene.add(brick, 4, np.eye(4))
    scene.add(brick, 1, transform(translation=np.array([0.0, 24.0, 0.0])))
    return scene
