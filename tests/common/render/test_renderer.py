"""Renderer: colour pixels, baked lighting, snap maps vs projected snaps, occlusion, caching, processes."""

from __future__ import annotations

import gc
import multiprocessing
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.colors import color
from common.bricks.rotations import transform
from common.bricks.shape import Polarity
from common.data.rc import RCConfig, sample_rc_scene
from common.render.camera import Camera
from common.render.meshes import BACKGROUND_RGB, GeometryCache, shade
from common.render.snapmap import SNAP_RADIUS, rasterise_snaps, snap_maps
from common.scene.scene import Scene

REPO = Path(__file__).resolve().parents[3]
BG = np.array(BACKGROUND_RGB, dtype=np.uint8)


@pytest.fixture(scope="module")
def renderer() -> Iterator[object]:
    from common.render.renderer import Renderer

    with Renderer() as r:
        yield r


@pytest.fixture(scope="module")
def occluding() -> Iterator[object]:
    from common.render.renderer import Renderer

    with Renderer(occlude_snaps=True) as r:
        yield r


def red_brick() -> Scene:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 4, np.eye(4))
    return scene


def world_snaps(scene: Scene) -> list[tuple[int, int, int, np.ndarray]]:
    """(instance, snap, polarity, world position) of every snap."""
    out = []
    for inst in scene.instances():
        for snap in inst.shape.snaps:
            out.append(
                (
                    inst.id,
                    snap.index,
                    int(snap.polarity),
                    inst.pose[:3, :3] @ snap.position + inst.pose[:3, 3],
                )
            )
    return out


@pytest.mark.egl
def test_empty_scene_is_background_and_zero_maps(renderer) -> None:
    out = renderer.render(Scene(), Camera.default())
    assert out.image.shape == (128, 128, 3) and out.image.dtype == np.uint8
    assert (out.image == BG).all()
    for snap_map in (out.pos_snaps, out.neg_snaps):
        assert snap_map.shape == (128, 128, 2) and snap_map.dtype == np.int32
        assert not snap_map.any()


@pytest.mark.egl
def test_red_brick_colour_pixels(renderer) -> None:
    scene = red_brick()
    out = renderer.render(scene, Camera.for_scene(scene))
    r, g, b = out.image[64, 64].astype(int)
    red = np.array(color(4).rgb)
    assert r > 2 * max(g, b) + 20
    assert 0.4 * red[0] <= r <= red[0]  # LDraw red times a lighting factor
    for corner in [(0, 0), (0, 127), (127, 0), (127, 127)]:
        np.testing.assert_array_equal(out.image[corner], BG)
    assert not (out.image == BG).all(axis=2)[48:80, 48:80].all()


@pytest.mark.egl
def test_blue_brick_to_the_right_shows_blue_on_the_right(renderer) -> None:
    scene = red_brick()
    camera = Camera.for_scene(scene)
    right_axis = camera.axis_frame()[:, 0]  # -X for the default camera
    scene.add(shape_by_name("brick_2x4"), 1, transform(translation=right_axis * 80.0))
    out = renderer.render(scene, camera)
    img = out.image.astype(int)
    blue = (img[..., 2] > img[..., 0] + 30) & (img[..., 2] > img[..., 1])
    red = (img[..., 0] > img[..., 2] + 30) & (img[..., 0] > img[..., 1] + 30)
    assert blue.sum() > 40 and red.sum() > 40
    cols = np.arange(128)[None, :]
    assert (cols * blue).sum() / blue.sum() > (cols * red).sum() / red.sum() + 5


@pytest.mark.egl
def test_faces_of_different_orientation_have_different_brightness(renderer) -> None:
    scene = red_brick()
    out = renderer.render(scene, Camera.for_scene(scene))
    reds = out.image[..., 0].astype(int)[(out.image != BG).any(axis=2)]
    red = color(4).rgb[0]
    expected = red * shade(np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]]))
    # The default camera sees the top (+Y), the +X side and the -Z side, each flat-shaded.
    for level in expected:
        assert (np.abs(reds - level) <= 2).sum() >= 8, (level, np.unique(reds))
    assert np.diff(np.sort(expected)).min() > 0.1 * red
    # Baked lighting keeps an ambient term: no face is black, from any side.
    normals = np.concatenate([np.eye(3), -np.eye(3)])
    assert (shade(normals) > 0.35).all() and np.diff(np.sort(shade(normals))).min() > 0.04


def _check_snap_maps(scene: Scene, camera: Camera, out) -> None:
    """Every snap appears within 1 px of its projection in its polarity's map, or a nearer snap does."""
    snaps = world_snaps(scene)
    pixels, depth = camera.project(np.array([p for *_, p in snaps]))
    depth_of = {(i, s): d for (i, s, _, _), d in zip(snaps, depth, strict=True)}
    maps = {1: out.pos_snaps, -1: out.neg_snaps}
    found = 0
    for (iid, sid, pol, _), (row, col), d in zip(snaps, pixels, depth, strict=True):
        r, c = int(round(row)), int(round(col))
        window = maps[pol][max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2].reshape(-1, 2)
        if any((w == (iid, sid)).all() for w in window):
            found += 1
            continue
        winner = tuple(int(v) for v in maps[pol][r, c])
        assert winner != (0, 0), f"snap {(iid, sid)} drew nothing at its own pixel"
        assert depth_of[winner] < d, f"snap {(iid, sid)} lost its pixel to a farther snap {winner}"
    assert found >= 0.6 * len(snaps)
    # Every drawn label is a real snap of the right polarity.
    for pol, snap_map in maps.items():
        for iid, sid in np.unique(snap_map.reshape(-1, 2), axis=0):
            if iid == 0:
                assert sid == 0
                continue
            assert int(scene[int(iid)].shape.snaps[int(sid)].polarity) == pol
    # Background far (> 3 px) from every projected snap.
    rows, cols = np.mgrid[0:128, 0:128]
    near = np.zeros((128, 128), dtype=bool)
    for row, col in pixels:
        near |= (rows - row) ** 2 + (cols - col) ** 2 <= 9.0
    assert not out.pos_snaps[~near].any() and not out.neg_snaps[~near].any()


@pytest.mark.egl
def test_snap_maps_agree_with_projected_snaps_single_brick(renderer) -> None:
    scene = red_brick()
    camera = Camera.for_scene(scene)
    out = renderer.render(scene, camera)
    _check_snap_maps(scene, camera, out)
    # Without occlusion all 8 studs and all 8 anti-studs are drawn, each a few pixels wide.
    for snap_map in (out.pos_snaps, out.neg_snaps):
        labels, counts = np.unique(snap_map[snap_map[..., 0] > 0], axis=0, return_counts=True)
        assert len(labels) == 8
        assert 2 <= np.median(counts) <= 12


@pytest.mark.egl
@pytest.mark.parametrize("seed", [0, 1])
def test_snap_maps_agree_with_projected_snaps_rc8(renderer, seed: int) -> None:
    scene = sample_rc_scene(RCConfig(bricks=8), np.random.default_rng(seed))
    camera = Camera.for_scene(scene).jiggled(np.random.default_rng(seed))
    _check_snap_maps(scene, camera, renderer.render(scene, camera))


@pytest.mark.egl
def test_occluded_option_hides_anti_studs_under_a_brick_seen_from_above(renderer, occluding) -> None:
    scene = red_brick()
    above = Camera.for_scene(scene)
    shown = renderer.render(scene, above)
    hidden = occluding.render(scene, above)
    assert (shown.neg_snaps[..., 0] > 0).sum() > 20
    assert not hidden.neg_snaps.any()
    studs = np.unique(hidden.pos_snaps[hidden.pos_snaps[..., 0] > 0], axis=0)
    assert len(studs) == 8  # the studs on top stay visible
    np.testing.assert_array_equal(hidden.image, shown.image)
    below = Camera(above.azimuth, -0.5, above.distance, above.fov, above.centre)
    from_below = occluding.render(scene, below)
    assert len(np.unique(from_below.neg_snaps[from_below.neg_snaps[..., 0] > 0], axis=0)) == 8
    assert not from_below.pos_snaps.any()


@pytest.mark.egl
def test_occluded_option_hides_snaps_covered_by_another_brick(occluding) -> None:
    scene = red_brick()
    top = scene.add(shape_by_name("plate_2x4"), 1, transform(translation=np.array([0.0, 8.0, 0.0])))
    camera = Camera.for_scene(scene)
    out = occluding.render(scene, camera)
    drawn = {tuple(v) for v in out.pos_snaps.reshape(-1, 2) if v[0]}
    assert drawn and all(iid == top for iid, _ in drawn)  # the red studs are inside the plate now


@pytest.mark.egl
def test_cache_returns_the_same_frame_until_scene_or_camera_changes(renderer) -> None:
    scene = red_brick()
    camera = Camera.for_scene(scene)
    first = renderer.render(scene, camera)
    draws = renderer.stats.gl_draws
    assert renderer.render(scene, Camera.for_scene(scene)) is first  # an equal camera is a hit
    assert renderer.render_image(scene, camera) is first.image
    assert renderer.stats.gl_draws == draws
    assert not first.image.flags.writeable and not first.pos_snaps.flags.writeable

    moved = renderer.render(scene, camera.jiggled(np.random.default_rng(0)))
    assert moved is not first and renderer.stats.gl_draws == draws + 1

    transformed = renderer.stats.instances_transformed
    scene.add(shape_by_name("brick_2x2"), 14, transform(translation=np.array([-80.0, 0.0, 0.0])))
    two = renderer.render(scene, camera)
    scene.move(2, transform(translation=np.array([-100.0, 0.0, 0.0])))
    edited = renderer.render(scene, camera)
    assert edited is not two and not np.array_equal(edited.image, two.image)
    assert renderer.stats.instances_transformed - transformed == 2  # the added brick, then the moved one
    assert renderer.render(scene, camera) is edited

    other = scene.copy()  # same content, different scene object: drawn, not confused with the first
    again = renderer.render(other, camera)
    assert again is not edited
    np.testing.assert_array_equal(again.image, edited.image)
    np.testing.assert_array_equal(again.pos_snaps, edited.pos_snaps)


@pytest.mark.egl
def test_camera_of_another_size_renders_at_the_renderers_size(renderer) -> None:
    scene = red_brick()
    big = Camera.for_scene(scene, width=300, height=200)
    out = renderer.render(scene, big)
    assert out.image.shape == (128, 128, 3)
    np.testing.assert_array_equal(out.image, renderer.render(scene, big.with_size(128, 128)).image)


@pytest.mark.egl
def test_two_renderers_in_one_process_alternate_correctly(renderer) -> None:
    from common.render.renderer import Renderer

    scenes = [red_brick(), sample_rc_scene(RCConfig(bricks=4), np.random.default_rng(3))]
    cameras = [Camera.for_scene(s) for s in scenes]
    reference = [renderer.render(s, c) for s, c in zip(scenes, cameras, strict=True)]
    reference = [(o.image.copy(), o.pos_snaps.copy(), o.neg_snaps.copy()) for o in reference]
    a, b = Renderer(), Renderer(64, 64)
    try:
        for _ in range(3):
            for index, r in enumerate((a, b)):
                for s, c, ref in zip(scenes, cameras, reference, strict=True):
                    out = r.render(s, c)
                    if index == 0:
                        np.testing.assert_array_equal(out.image, ref[0])
                        np.testing.assert_array_equal(out.pos_snaps, ref[1])
                        np.testing.assert_array_equal(out.neg_snaps, ref[2])
                    else:
                        assert out.image.shape == (64, 64, 3) and out.pos_snaps.any()
        b.close()  # closing (or dropping) one renderer must not break the others
        b.close()
        c = Renderer(32, 32)
        del c
        gc.collect()
        out = a.render(scenes[1], cameras[1].jiggled(np.random.default_rng(9)))
        assert out.pos_snaps.any()
        np.testing.assert_array_equal(renderer.render(scenes[0], cameras[0]).image, reference[0][0])
    finally:
        a.close()
        b.close()
    with pytest.raises(RuntimeError, match="closed"):
        a.render(scenes[0], cameras[0])


@pytest.mark.egl
def test_renderer_starts_in_a_freshly_spawned_process() -> None:
    from common.render.renderer import probe

    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(1) as pool:
        info = pool.apply(probe, (32,))
    assert info["pid"] != os.getpid()
    assert info["platform"] == "egl"
    assert info["image_shape"] == (32, 32, 3)
    assert info["brick_pixels"] > 5 and info["stud_pixels"] > 0


def test_render_package_sets_egl_and_the_numpy_shim_itself() -> None:
    code = (
        "import os, numpy as np\n"
        "assert 'PYOPENGL_PLATFORM' not in os.environ and not hasattr(np, 'infty')\n"
        "assert 'LP_NUM_THREADS' not in os.environ\n"
        "from common.render.renderer import load_pyrender\n"
        "pyrender = load_pyrender()\n"
        "assert os.environ['PYOPENGL_PLATFORM'] == 'egl' and np.infty == np.inf\n"
        "assert os.environ['LP_NUM_THREADS'] == '0'  # llvmpipe rasterises in the calling thread\n"
        "import trimesh\n"
        "mesh = pyrender.Mesh.from_trimesh(trimesh.creation.box())\n"
        "print(mesh.bounds.tolist())  # pyrender's bounds use np.infty\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("PYOPENGL_PLATFORM", "LP_NUM_THREADS")}
    subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, check=True, timeout=120)


def test_a_chosen_rasteriser_thread_count_is_kept() -> None:
    code = (
        "import os\n"
        "from common.render.renderer import load_pyrender\n"
        "load_pyrender()\n"
        "assert os.environ['LP_NUM_THREADS'] == '2'\n"
    )
    env = {**os.environ, "LP_NUM_THREADS": "2"}
    subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, check=True, timeout=120)


@pytest.mark.egl
def test_render_view_is_a_larger_picture_of_the_same_view(renderer) -> None:
    from common.render.renderer import render_view

    scene = sample_rc_scene(RCConfig(bricks=4), np.random.default_rng(2))
    camera = Camera.for_scene(scene)
    view = render_view(scene, camera, size=256)
    small = renderer.render_image(scene, camera)
    assert view.shape == (256, 256, 3) and view.dtype == np.uint8
    covered_view = (view != BG).any(axis=2).mean()
    covered_small = (small != BG).any(axis=2).mean()
    assert covered_view == pytest.approx(covered_small, rel=0.25)
    assert render_view(scene, camera, size=256) is view  # cached until the scene changes


def test_snap_proxy_radius_matches_ltron() -> None:
    assert SNAP_RADIUS == 6.0
    assert int(Polarity.STUD) == 1


def test_rasteriser_z_buffers_nearer_snaps_and_occludes_by_depth() -> None:
    camera = Camera.default(centre=(0.0, 0.0, 0.0))
    toward = camera.pose[:3, 2]  # unit vector from the centre toward the camera
    positions = np.array([[0.0, 0.0, 0.0], toward * 30.0, camera.pose[:3, 0] * 100.0])
    labels = np.array([[1, 0], [2, 5], [3, 1]])
    out = rasterise_snaps(camera, positions, labels)
    assert tuple(out[64, 64]) == (2, 5) or tuple(out[63, 63]) == (2, 5)  # the nearer one wins
    assert not (out[..., 0] == 1).any() or (out[..., 0] == 1).sum() < (out[..., 0] == 2).sum()
    # A wall at depth 400 hides the snaps behind it (450 LDU away) but not the one in front (420).
    wall = np.full((128, 128), 400.0)
    hidden = rasterise_snaps(camera, positions[[0, 2]], labels[[0, 2]], body_depth=wall)
    assert not hidden.any()
    front = rasterise_snaps(camera, positions[[1]], labels[[1]], body_depth=np.full((128, 128), 421.0))
    assert (front[..., 0] == 2).sum() >= 3
    pos, neg = snap_maps(camera, positions, np.array([1, -1, 1]), labels)
    assert (neg[..., 0] == 2).any() and not (pos[..., 0] == 2).any()
    assert (pos[..., 0] == 1).sum() >= 3  # alone in its map, nothing nearer hides it
    assert (pos[..., 0] == 3).sum() >= 3 and np.argwhere(pos[..., 0] == 3)[:, 1].min() > 70  # to the right


def test_rasteriser_handles_large_and_offscreen_proxies() -> None:
    close = Camera(azimuth=0.0, elevation=0.0, distance=40.0, fov=1.0, centre=(0.0, 0.0, 0.0))
    out = rasterise_snaps(close, np.array([[0.0, 0.0, 0.0], [1e4, 0.0, 0.0]]), np.array([[1, 2], [3, 4]]))
    radius_px = SNAP_RADIUS * close.focal_px / 40.0
    assert (out[..., 0] == 1).sum() == pytest.approx(np.pi * radius_px**2, rel=0.1)
    assert not (out[..., 0] == 3).any()
    behind = rasterise_snaps(close, np.array([[0.0, 0.0, 100.0]]), np.array([[1, 1]]))
    assert not behind.any()
    assert not rasterise_snaps(close, np.zeros((0, 3)), np.zeros((0, 2), int)).any()


def test_geometry_cache_reuses_instances_across_edits_and_two_scenes() -> None:
    a = sample_rc_scene(RCConfig(bricks=4), np.random.default_rng(0))
    b = sample_rc_scene(RCConfig(bricks=3), np.random.default_rng(1))

    def items(scene: Scene) -> list[tuple[int, object, int, np.ndarray]]:
        return [(i.id, i.shape, i.color, i.pose) for i in scene.instances()]

    cache = GeometryCache()
    first = cache.merge(items(a))
    assert cache.misses == 4 and cache.hits == 0
    assert first.vertices.shape[1] == 7 and first.vertices.dtype == np.float32
    assert len(first.snap_labels) == sum(len(i.shape.snaps) for i in a.instances())
    cache.merge(items(b))
    cache.merge(items(a))  # alternating between two scenes reuses both
    cache.merge(items(b))
    assert cache.misses == 7
    moved = a.instances()[-1]
    a.move(moved.id, moved.pose @ transform(translation=np.array([0.0, 8.0, 0.0])))
    again = cache.merge(items(a))
    assert cache.misses == 8  # only the moved instance was transformed again
    np.testing.assert_array_equal(again.snap_labels, first.snap_labels)
