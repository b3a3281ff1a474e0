"""Renderer speed: ms per full observation (colour + both snap maps) against a naive pyrender baseline.

Scenes: RC-2 and RC-8 (sample_rc_scene, seed 0) and a deterministic 40-brick stack of catalog bricks
and plates (`scene_40`). Every timed repetition first edits the scene (one brick moved to and fro, not
timed) so the renderer's frame cache cannot answer; the cached-frame time is reported separately.

The naive baseline is what one writes first with pyrender: one node per brick with pyrender's default
(PBR) shading and a directional light, plus one FLAT pass per polarity with one node per brick holding
that brick's snap proxies (8-section discs, id colours per vertex). It gets the same edits (a node
``set_pose``, which costs almost nothing).

Also measured, for the snap-map design choice (docs/render.md): the numpy rasteriser against two GL
id passes over merged proxy meshes kept in the colour pass's pyrender scene (node visibility toggled).

By default the process is pinned to one CPU core (the target is "<= 8 ms at 40 bricks on one core");
``--cores 0`` leaves the affinity alone. Medians throughout: the machines are shared and noisy.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bench.common import parse_args, pin_cores, report
from common.bricks.catalog import shape_by_name
from common.bricks.colors import RC_COLORS
from common.bricks.colors import color as ldraw_color
from common.bricks.rotations import transform
from common.bricks.shape import PLATE_HEIGHT, STUD_PITCH, Polarity
from common.data.rc import RCConfig, sample_rc_scene
from common.render.camera import Camera
from common.render.meshes import BACKGROUND_RGB, GeometryCache, shape_geometry
from common.render.renderer import release_offscreen
from common.render.snapmap import snap_maps
from common.scene.scene import Scene


def scene_40() -> Scene:
    """40 bricks and plates in 4 connected layers of 2 x 5 parts (2x4 and 2x2 footprints), RC colours.

    Layers alternate bricks (24 LDU) and plates (8 LDU); odd layers are shifted by one stud so that
    every part rests on two below it. 640 snaps, about 10k triangles.
    """
    scene = Scene()
    top = 0.0
    kinds = (("brick_2x4", "brick_2x2"), ("plate_2x4", "plate_2x2"))
    for layer in range(4):
        names = kinds[layer % 2]
        height = 3 * PLATE_HEIGHT if layer % 2 == 0 else PLATE_HEIGHT
        shift = STUD_PITCH if layer % 2 else 0.0
        for col in range(2):
            for row in range(5):
                index = layer * 10 + col * 5 + row
                shape = shape_by_name(names[0] if (col + row) % 3 else names[1])
                x = (col - 0.5) * 4 * STUD_PITCH + shift
                z = (row - 2) * 2 * STUD_PITCH
                pose = transform(translation=np.array([x, top + height, z]))
                scene.add(shape, RC_COLORS[index % len(RC_COLORS)], pose, check_collision=False)
        top += height
    return scene


def _edit(scene: Scene) -> Callable[[int], None]:
    """A scene edit per repetition: the last instance moved up by 0 or 8 LDU (alternating)."""
    last = scene.instances()[-1]
    base = last.pose.copy()

    def edit(repeat: int) -> None:
        pose = base.copy()
        pose[1, 3] += PLATE_HEIGHT * (repeat % 2)
        scene.move(last.id, pose)

    return edit


def _median_ms(setup: Callable[[int], object], timed: Callable[[], object], repeats: int) -> float:
    times = []
    for repeat in range(repeats):
        setup(repeat)
        start = time.perf_counter()
        timed()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def _disc(radius: float = 6.0, sections: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """A disc in the local XZ plane (normal +Y): vertices and triangles."""
    angles = np.linspace(0.0, 2 * np.pi, sections, endpoint=False)
    ring = np.column_stack([radius * np.cos(angles), np.zeros(sections), radius * np.sin(angles)])
    verts = np.vstack([[0.0, 0.0, 0.0], ring])
    faces = np.array([[0, 1 + (i + 1) % sections, 1 + i] for i in range(sections)])
    return verts, faces


def _id_rgba(instance: int, snap: int) -> np.ndarray:
    """(instance, snap) packed exactly into RGB bytes: instance in R,G (16 bits), snap in B (8 bits)."""
    return np.array([instance & 255, instance >> 8, snap, 255], dtype=np.float64) / 255.0


def _proxies(iid: int, shape: Any, pose: np.ndarray, polarity: Polarity) -> tuple[np.ndarray, np.ndarray]:
    """One instance's snap proxies of one polarity as a triangle soup: (positions, rgba id colours)."""
    verts, faces = _disc()
    tri_local = verts[faces].reshape(-1, 3)
    pos_parts, col_parts = [np.zeros((0, 3))], [np.zeros((0, 4))]
    for snap in shape.snaps:
        if snap.polarity != polarity:
            continue
        world = pose @ snap.frame
        pos_parts.append(tri_local @ world[:3, :3].T + world[:3, 3])
        col_parts.append(np.tile(_id_rgba(iid, snap.index), (len(tri_local), 1)))
    return np.concatenate(pos_parts), np.concatenate(col_parts)


class NaiveRenderer:
    """The baseline: one pyrender node per brick, default shading, one FLAT node per brick per polarity."""

    def __init__(self, scene: Scene, width: int = 128, height: int = 128) -> None:
        from common.render.renderer import load_pyrender

        pr = load_pyrender()
        self.pr = pr
        self.gl = pr.OffscreenRenderer(width, height)
        background = np.array([*BACKGROUND_RGB, 255]) / 255.0
        self.colour_scene = pr.Scene(bg_color=background, ambient_light=np.full(3, 0.3))
        self.snap_scenes = {p: pr.Scene(bg_color=(0.0, 0.0, 0.0, 1.0)) for p in Polarity}
        self.cam = Camera.default(width=width, height=height)
        self.cam_nodes = []
        for sc in (self.colour_scene, *self.snap_scenes.values()):
            cam = pr.PerspectiveCamera(yfov=self.cam.fov, znear=self.cam.near, zfar=self.cam.far)
            self.cam_nodes.append((sc, sc.add(cam, pose=self.cam.pose)))
        self.colour_scene.add(pr.DirectionalLight(intensity=3.0), pose=self.cam.pose)
        self.nodes: dict[int, list[tuple[Any, Any]]] = {}
        meshes: dict[tuple[str, int], Any] = {}
        for inst in scene.instances():
            key = (inst.shape.name, inst.color)
            if key not in meshes:
                rgb = np.array(ldraw_color(inst.color).rgb) / 255.0
                material = pr.MetallicRoughnessMaterial(baseColorFactor=(*rgb, 1.0), metallicFactor=0.0)
                meshes[key] = pr.Mesh.from_trimesh(inst.shape.mesh, material=material, smooth=False)
            node = self.colour_scene.add(meshes[key], pose=inst.pose)
            self.nodes[inst.id] = [(self.colour_scene, node)]
        flat = pr.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0), doubleSided=True)
        for polarity, sc in self.snap_scenes.items():
            for inst in scene.instances():
                positions, colours = _proxies(inst.id, inst.shape, np.eye(4), polarity)
                if len(positions) == 0:
                    continue
                prim = pr.Primitive(positions=positions, color_0=colours, material=flat, mode=4)
                node = sc.add(pr.Mesh([prim]), pose=inst.pose)
                self.nodes[inst.id].append((sc, node))

    def render(self, scene: Scene, camera: Camera) -> tuple[np.ndarray, ...]:
        """Colour image and two id images (poses synced from the scene)."""
        for inst in scene.instances():
            for sc, node in self.nodes[inst.id]:
                sc.set_pose(node, inst.pose)
        for sc, node in self.cam_nodes:
            sc.set_pose(node, camera.pose)
        colour, _ = self.gl.render(self.colour_scene)
        flat = self.pr.RenderFlags.FLAT
        pos, _ = self.gl.render(self.snap_scenes[Polarity.STUD], flags=flat)
        neg, _ = self.gl.render(self.snap_scenes[Polarity.ANTI_STUD], flags=flat)
        return colour, pos, neg

    def close(self) -> None:
        """Free the context."""
        release_offscreen(self.gl)


class GlSnapPasses:
    """The GL alternative for snap maps: merged colour mesh + two merged proxy meshes in one scene."""

    def __init__(self, scene: Scene, width: int = 128, height: int = 128) -> None:
        from common.render.renderer import load_pyrender

        pr = load_pyrender()
        self.pr = pr
        self.gl = pr.OffscreenRenderer(width, height)
        self.sc = pr.Scene(bg_color=(0.0, 0.0, 0.0, 1.0))
        cam = Camera.default(width=width, height=height)
        self.cam_node = self.sc.add(pr.PerspectiveCamera(yfov=cam.fov, znear=cam.near, zfar=cam.far))
        merged = GeometryCache().merge((i.id, i.shape, i.color, i.pose) for i in scene.instances())
        material = pr.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0))
        body = pr.Primitive(positions=merged.positions, color_0=merged.colors, material=material, mode=4)
        self.body = pr.Mesh([body])
        self.sc.add(self.body)
        flat = pr.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0), doubleSided=True)
        self.proxies = []
        for polarity in Polarity:
            soups = [_proxies(i.id, i.shape, i.pose, polarity) for i in scene.instances()]
            positions = np.concatenate([p for p, _ in soups])
            colours = np.concatenate([c for _, c in soups])
            mesh = pr.Mesh([pr.Primitive(positions=positions, color_0=colours, material=flat, mode=4)])
            self.sc.add(mesh)
            self.proxies.append(mesh)

    def body_depth(self, camera: Camera) -> np.ndarray:
        """Linear depth of the brick bodies (the colour pass's depth buffer)."""
        self.sc.set_pose(self.cam_node, camera.pose)
        for mesh in self.proxies:
            mesh.is_visible = False
        self.body.is_visible = True
        _, depth = self.gl.render(self.sc, flags=self.pr.RenderFlags.FLAT)
        return np.asarray(depth)

    def render(self, camera: Camera, snaps: bool = True) -> list[np.ndarray]:
        """Colour pass, then (if snaps) one pass per polarity with only that proxy mesh visible."""
        self.sc.set_pose(self.cam_node, camera.pose)
        flat = self.pr.RenderFlags.FLAT
        out = []
        meshes = [self.body, *self.proxies] if snaps else [self.body]
        for shown in meshes:
            for mesh in [self.body, *self.proxies]:
                mesh.is_visible = mesh is shown
            colour, _ = self.gl.render(self.sc, flags=flat)
            out.append(colour)
        return out

    def close(self) -> None:
        """Free the context."""
        release_offscreen(self.gl)


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__.splitlines()[0] if __doc__ else "", argv)
    pinned = pin_cores(args.cores)
    repeats = 30 if args.quick else 200
    from common.render.renderer import Renderer

    scenes = {
        "rc2": sample_rc_scene(RCConfig(bricks=2), np.random.default_rng(0)),
        "rc8": sample_rc_scene(RCConfig(bricks=8), np.random.default_rng(0)),
        "40": scene_40(),
    }
    print(f"render: 128x128, medians over {repeats} repetitions, {pinned}")
    figures: dict[str, float] = {}
    units: dict[str, str] = {}

    def put(name: str, value: float, unit: str = "ms") -> None:
        figures[name], units[name] = round(value, 4), unit

    renderer = Renderer(128, 128)
    occluding = Renderer(128, 128, occlude_snaps=True)
    print(f"  GL: {renderer.gl_info()['renderer']}")
    for name, scene in scenes.items():
        camera = Camera.for_scene(scene)
        edit = _edit(scene)
        renderer.render(scene, camera)  # warm-up: shader compile, first upload

        def observe(scene: Scene = scene, camera: Camera = camera) -> None:
            renderer.render(scene, camera)

        obs = _median_ms(edit, observe, repeats)
        put(f"obs_ms_{name}", obs)
        tris = sum(len(shape_geometry(i.shape).triangles) for i in scene.instances())
        snaps = sum(len(i.shape.snaps) for i in scene.instances())
        print(f"  {name}: {len(scene)} bricks, {tris} triangles, {snaps} snaps: {obs:.2f} ms per observation")
    scene = scenes["40"]
    camera = Camera.for_scene(scene)
    edit = _edit(scene)
    rng = np.random.default_rng(0)
    jiggles = [camera.jiggled(rng) for _ in range(repeats)]
    cam_only = _median_ms(lambda r: None, lambda: renderer.render(scene, jiggles.pop()), repeats)
    put("obs_ms_40_camera_only", cam_only)
    renderer.render(scene, camera)
    cached = _median_ms(lambda r: None, lambda: renderer.render(scene, camera), repeats)
    put("cached_obs_ms", cached)
    occluding.render(scene, camera)
    put("obs_ms_40_occluded", _median_ms(edit, lambda: occluding.render(scene, camera), repeats))
    image_only = _median_ms(edit, lambda: renderer.render_image(scene, camera), repeats)
    put("image_ms_40", image_only)
    print(f"  40, camera change only: {cam_only:.2f} ms; cached frame: {1e3 * cached:.1f} us")
    print(f"  40, occluded snaps: {figures['obs_ms_40_occluded']:.2f} ms; colour only: {image_only:.2f} ms")

    # Snap-map design choice: numpy rasteriser vs two merged GL id passes (same scene, same camera).
    merged = GeometryCache().merge((i.id, i.shape, i.color, i.pose) for i in scene.instances())
    gl_passes = GlSnapPasses(scene)
    body_depth = gl_passes.body_depth(camera)

    def numpy_maps(body: np.ndarray | None) -> None:
        snap_maps(camera, merged.snap_positions, merged.snap_polarities, merged.snap_labels, body)

    put("snapmap_numpy_ms_40", _median_ms(lambda r: None, lambda: numpy_maps(None), repeats))
    put("snapmap_numpy_occluded_ms_40", _median_ms(lambda r: None, lambda: numpy_maps(body_depth), repeats))
    gl_passes.render(camera)
    cams = [camera.jiggled(rng) for _ in range(2 * repeats)]
    gl_all = _median_ms(lambda r: None, lambda: gl_passes.render(cams.pop()), repeats)
    gl_colour = _median_ms(lambda r: None, lambda: gl_passes.render(cams.pop(), snaps=False), repeats)
    gl_passes.close()
    put("snapmap_gl_ms_40", gl_all - gl_colour)
    print(
        f"  snap maps at 40 bricks: numpy {figures['snapmap_numpy_ms_40']:.2f} ms "
        f"(occluded {figures['snapmap_numpy_occluded_ms_40']:.2f} ms), "
        f"two merged GL id passes {figures['snapmap_gl_ms_40']:.2f} ms"
    )

    naive = NaiveRenderer(scene)
    naive.render(scene, camera)
    naive_ms = _median_ms(edit, lambda: naive.render(scene, camera), max(10, repeats // 4))
    naive.close()
    put("naive_obs_ms_40", naive_ms)
    put("speedup_40", naive_ms / figures["obs_ms_40"], "x")
    print(f"  naive (node per brick, PBR, FLAT proxy node per brick): {naive_ms:.2f} ms per observation")
    renderer.close()
    occluding.close()
    report("render", figures, units)


if __name__ == "__main__":
    main()
