"""The observation renderer: pyrender offscreen (EGL) colour image plus numpy snap maps, with caching.

One `Renderer` owns one pyrender ``OffscreenRenderer`` (its own EGL context) and one pyrender scene
holding a camera and a single merged mesh of every brick: per-vertex colours with Lambert lighting
baked in (`common.render.meshes`), drawn with ``RenderFlags.FLAT`` and pyrender's 4x MSAA. Snap maps
come from `common.render.snapmap` (numpy, no GL), occluded by the colour pass's depth buffer when
``occlude_snaps`` is set.

Caching, from cheapest to dearest:
- same scene object, same ``Scene.version`` and an equal `Camera`: the previous `RenderOutput` object
  is returned as is (its arrays are read-only for that reason);
- camera changed only: one GL draw of the existing mesh and a new rasterisation of the snaps;
- scene changed: the merged mesh is rebuilt from per-instance pieces cached by (shape, colour, pose),
  so only instances that changed are transformed again, and uploaded as one buffer.

Renderers are independent: several can live in one process and alternate (each call makes its own
context current), and one can be created in a freshly spawned process. They are not thread-safe, and
must be created in the process that uses them (an EGL context does not survive a fork).
"""

from __future__ import annotations

import atexit
import os
import time
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.render.camera import Camera
from common.render.gl import interleaved_primitive_type, load_pyrender, release_offscreen
from common.render.meshes import BACKGROUND_RGB, GeometryCache, MergedGeometry
from common.render.protocol import RenderOutput
from common.render.snapmap import mated_snaps, snap_maps
from common.scene.scene import Scene


@dataclass
class RenderStats:
    """Counters a renderer keeps (for tests, benchmarks and metrics)."""

    frames: int = 0
    """render()/render_image() calls."""
    cached_frames: int = 0
    """Calls answered from the cache without drawing."""
    gl_draws: int = 0
    """Colour passes drawn."""
    mesh_rebuilds: int = 0
    """Times the merged mesh was rebuilt after a scene change."""
    instances_transformed: int = 0
    """Instances whose geometry was transformed and baked afresh (cache misses)."""
    instances_reused: int = 0
    """Instances whose cached geometry was reused in a rebuild (cache hits)."""


_FrameKey = tuple[int, int, Camera]


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


class Renderer:
    """Colour image and snap maps of a scene seen by a camera, drawn offscreen at a fixed size.

    Args:
        width: image width in pixels.
        height: image height in pixels.
        occlude_snaps: hide snaps behind brick bodies (default False: every snap is drawn, LTRON's
            default).

    A camera of another size is used at this renderer's size (``camera.with_size(width, height)``),
    so pixel coordinates follow that camera's `Camera.project`.

    Example:
        with Renderer() as renderer:
            out = renderer.render(scene, Camera.for_scene(scene))
            out.image, out.pos_snaps, out.neg_snaps
    """

    def __init__(self, width: int = 128, height: int = 128, occlude_snaps: bool = False) -> None:
        self._closed = True  # until the context exists (close() and __del__ then do nothing)
        pyrender = load_pyrender()
        self._pyrender = pyrender
        self.width = int(width)
        self.height = int(height)
        self.occlude_snaps = bool(occlude_snaps)
        self.stats = RenderStats()
        self._gl: Any = pyrender.OffscreenRenderer(self.width, self.height)
        self._closed = False
        background = np.array([*BACKGROUND_RGB, 255], dtype=np.float64) / 255.0
        self._gl_scene: Any = pyrender.Scene(bg_color=background, ambient_light=np.zeros(3))
        default = Camera.default(width=self.width, height=self.height)
        self._gl_camera: Any = pyrender.PerspectiveCamera(
            yfov=default.fov, znear=default.near, zfar=default.far, aspectRatio=default.aspect
        )
        self._camera_node = self._gl_scene.add(self._gl_camera, pose=default.pose)
        self._material = pyrender.MetallicRoughnessMaterial(
            baseColorFactor=(1.0, 1.0, 1.0, 1.0), metallicFactor=0.0, roughnessFactor=1.0
        )
        self._mesh_node: Any = None
        self._geometry_cache = GeometryCache()
        self._merged: MergedGeometry | None = None
        self._scene_ref: weakref.ref[Scene] | None = None
        self._scene_version = -1
        self._scene_token = 0
        """Bumped whenever the drawn geometry changes; part of every frame key."""
        self._colour_key: _FrameKey | None = None
        self._colour: np.ndarray | None = None
        self._depth: np.ndarray | None = None
        self._output_key: _FrameKey | None = None
        self._output: RenderOutput | None = None

    # ------------------------------------------------------------------ public API

    def render(self, scene: Scene, camera: Camera) -> RenderOutput:
        """Colour image and both snap maps; the same object again when neither scene nor camera changed."""
        camera = self._fit(camera)
        key = self._sync(scene, camera)
        self.stats.frames += 1
        if self._output is not None and self._output_key == key:
            self.stats.cached_frames += 1
            return self._output
        image, depth = self._colour_pass(key, camera)
        assert self._merged is not None
        merged = self._merged
        body = depth if self.occlude_snaps else None
        pos, neg = snap_maps(
            camera,
            merged.snap_positions,
            merged.snap_polarities,
            merged.snap_labels,
            body,
            mated=mated_snaps(scene, merged.snap_labels),
        )
        self._output = RenderOutput(image=image, pos_snaps=_frozen(pos), neg_snaps=_frozen(neg))
        self._output_key = key
        return self._output

    def render_image(self, scene: Scene, camera: Camera) -> np.ndarray:
        """Colour image only (read-only array), e.g. for people views and episode logs."""
        camera = self._fit(camera)
        key = self._sync(scene, camera)
        self.stats.frames += 1
        if self._output is not None and self._output_key == key:
            self.stats.cached_frames += 1
            return self._output.image
        if self._colour is not None and self._colour_key == key:
            self.stats.cached_frames += 1
            return self._colour
        image, _ = self._colour_pass(key, camera)
        return image

    def gl_info(self) -> dict[str, str]:
        """The GL vendor, renderer and version strings of this renderer's context."""
        from OpenGL.GL import GL_RENDERER, GL_VENDOR, GL_VERSION, glGetString

        self._gl._platform.make_current()
        try:
            names = {"vendor": GL_VENDOR, "renderer": GL_RENDERER, "version": GL_VERSION}
            return {name: glGetString(enum).decode() for name, enum in names.items()}
        finally:
            self._gl._platform.make_uncurrent()

    def close(self) -> None:
        """Free the GL context and buffers; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        self._output = self._colour = self._depth = None
        gl, self._gl = self._gl, None
        release_offscreen(gl)

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        # Runs before pyrender's OffscreenRenderer.__del__, whose eglTerminate would break other renderers.
        try:
            self.close()
        except Exception:  # interpreter shutdown: EGL may already be gone
            pass

    # ------------------------------------------------------------------ internals

    def _fit(self, camera: Camera) -> Camera:
        if self._closed:
            raise RuntimeError("this Renderer is closed")
        if (camera.width, camera.height) != (self.width, self.height):
            camera = camera.with_size(self.width, self.height)
        return camera

    def _sync(self, scene: Scene, camera: Camera) -> _FrameKey:
        """Bring the GL mesh up to date with the scene; return the frame key for this scene and camera."""
        same_scene = self._scene_ref is not None and self._scene_ref() is scene
        if not same_scene or scene.version != self._scene_version or self._merged is None:
            cache = self._geometry_cache
            hits, misses = cache.hits, cache.misses
            merged = cache.merge((i.id, i.shape, i.color, i.pose) for i in scene.instances())
            self.stats.instances_transformed += cache.misses - misses
            self.stats.instances_reused += cache.hits - hits
            self._replace_mesh(merged)
            self._merged = merged
            self._scene_ref = weakref.ref(scene)
            self._scene_version = scene.version
            self._scene_token += 1
        return (self._scene_token, scene.version, camera)

    def _replace_mesh(self, merged: MergedGeometry) -> None:
        if self._mesh_node is not None:
            self._gl_scene.remove_node(self._mesh_node)
            self._mesh_node = None
        if not merged.empty:
            primitive = interleaved_primitive_type()(merged.vertices, self._material)
            mesh = self._pyrender.Mesh(primitives=[primitive])
            self._mesh_node = self._gl_scene.add(mesh)
        self.stats.mesh_rebuilds += 1

    def _colour_pass(self, key: _FrameKey, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        if self._colour is not None and self._colour_key == key and self._depth is not None:
            return self._colour, self._depth
        gl_camera = self._gl_camera
        gl_camera.yfov, gl_camera.znear, gl_camera.zfar = camera.fov, camera.near, camera.far
        gl_camera.aspectRatio = camera.aspect
        self._gl_scene.set_pose(self._camera_node, camera.pose)
        colour, depth = self._gl.render(self._gl_scene, flags=self._pyrender.RenderFlags.FLAT)
        self.stats.gl_draws += 1
        self._colour, self._depth = _frozen(colour), _frozen(depth)
        self._colour_key = key
        return self._colour, self._depth


_VIEW_RENDERERS: dict[tuple[int, int], Renderer] = {}


def render_view(scene: Scene, camera: Camera, size: int = 512) -> np.ndarray:
    """A larger colour view for people (pictures, episode logs): size x size pixels, 4x MSAA.

    Uses one renderer per size per process, created on first use and closed at exit; the camera's view
    is kept and only its image size changes. Returns a read-only (size, size, 3) uint8 array.
    """
    key = (os.getpid(), int(size))
    renderer = _VIEW_RENDERERS.get(key)
    if renderer is None:
        renderer = Renderer(int(size), int(size))
        _VIEW_RENDERERS[key] = renderer
    return renderer.render_image(scene, camera.with_size(int(size), int(size)))


@atexit.register
def _close_view_renderers() -> None:
    pid = os.getpid()
    for (owner, _), renderer in list(_VIEW_RENDERERS.items()):
        if owner == pid:
            renderer.close()
    _VIEW_RENDERERS.clear()


def probe(size: int = 32) -> dict[str, Any]:
    """Check that this process can render: one brick drawn from scratch, with GL info and timings.

    Meant for service start-up checks and for tests that spawn a fresh process (importable by name,
    so a ``spawn`` multiprocessing context can run it).
    """
    from common.bricks.catalog import shape_by_name

    start = time.perf_counter()
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 4, np.eye(4))
    with Renderer(size, size) as renderer:
        created = time.perf_counter()
        out = renderer.render(scene, Camera.for_scene(scene))
        info = renderer.gl_info()
    done = time.perf_counter()
    return {
        "pid": os.getpid(),
        "platform": os.environ.get("PYOPENGL_PLATFORM", ""),
        **info,
        "image_shape": tuple(out.image.shape),
        "brick_pixels": int((out.image != np.array(BACKGROUND_RGB, np.uint8)).any(axis=2).sum()),
        "stud_pixels": int((out.pos_snaps[..., 0] > 0).sum()),
        "create_s": created - start,
        "render_s": done - created,
    }
