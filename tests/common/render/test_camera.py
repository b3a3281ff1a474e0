"""Camera: LTRON's default view, scene centring, projection, jiggle and the camera-aligned axis frame."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import ORTHOGONAL_ROTATIONS, transform
from common.render.camera import Camera, rounded_centre
from common.scene.scene import Scene

REPO = Path(__file__).resolve().parents[3]


def test_default_parameters() -> None:
    cam = Camera.default()
    assert cam.azimuth == pytest.approx(math.radians(135))
    assert cam.elevation == pytest.approx(math.radians(30))
    assert cam.distance == 450.0
    assert cam.fov == pytest.approx(math.radians(60))
    assert (cam.near, cam.far) == (10.0, 50000.0)
    assert (cam.width, cam.height) == (128, 128)
    assert cam.centre == (0.0, 0.0, 0.0)


def test_default_camera_sits_above_on_the_plus_x_minus_z_side() -> None:
    cam = Camera.default(centre=(20.0, 8.0, -40.0))
    offset = cam.position - np.array(cam.centre)
    assert np.linalg.norm(offset) == pytest.approx(450.0)
    assert offset[1] == pytest.approx(450.0 * math.sin(math.radians(30)))  # 30 degrees above
    assert offset[0] > 0 and offset[2] < 0 and offset[0] == pytest.approx(-offset[2])
    # It looks at the centre: the camera's -Z axis points from its position to the centre.
    forward = -cam.pose[:3, 2]
    np.testing.assert_allclose(forward, -offset / np.linalg.norm(offset), atol=1e-12)


def test_pose_and_view_are_inverse_rigid_transforms() -> None:
    cam = Camera.default(centre=(10.0, -8.0, 30.0)).jiggled(np.random.default_rng(3))
    np.testing.assert_allclose(cam.pose @ cam.view, np.eye(4), atol=1e-9)
    assert np.linalg.det(cam.pose[:3, :3]) == pytest.approx(1.0)
    assert not cam.pose.flags.writeable  # cached and shared: read-only


def test_for_scene_rounds_the_box_centre_to_the_20_8_20_grid() -> None:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 4, transform(translation=np.array([37.0, 0.0, -13.0])))
    # brick_2x4 box: x [-40, 40], y [-24, 4], z [-20, 20] around its origin; centre (37, -10, -13).
    assert Camera.for_scene(scene).centre == (40.0, -8.0, -20.0)
    assert Camera.for_scene(scene, width=64, height=32).width == 64
    assert rounded_centre(np.array([[-1.0, -3.0, -1.0], [1.0, 1.0, 1.0]])) == (0.0, 0.0, 0.0)


def test_for_empty_scene_is_centred_on_the_origin() -> None:
    assert Camera.for_scene(Scene()).centre == (0.0, 0.0, 0.0)


def test_project_centre_lands_on_the_image_centre() -> None:
    for width, height in ((128, 128), (96, 64)):
        cam = Camera.default(centre=(20.0, 8.0, -20.0), width=width, height=height)
        pixels, depth = cam.project(np.array([cam.centre]))
        np.testing.assert_allclose(pixels[0], [(height - 1) / 2, (width - 1) / 2], atol=1e-9)
        assert depth[0] == pytest.approx(450.0)


def test_right_projects_right_and_up_projects_up() -> None:
    cam = Camera.default()
    right, up = cam.pose[:3, 0], np.array([0.0, 1.0, 0.0])
    pixels, _ = cam.project(np.array([[0.0, 0.0, 0.0], right * 20.0, up * 20.0]))
    centre, to_right, higher = pixels
    assert to_right[1] > centre[1] + 3 and to_right[0] == pytest.approx(centre[0], abs=1e-9)
    assert higher[0] < centre[0] - 3  # rows grow downward


def test_project_matches_the_opengl_matrices() -> None:
    cam = Camera.default(centre=(0.0, -8.0, 20.0), width=160, height=120).jiggled(np.random.default_rng(1))
    points = np.random.default_rng(2).uniform(-150, 150, size=(50, 3))
    clip = np.column_stack([points, np.ones(len(points))]) @ (cam.projection @ cam.view).T
    ndc = clip[:, :3] / clip[:, 3:]
    expected_col = (ndc[:, 0] + 1) * cam.width / 2 - 0.5
    expected_row = (1 - ndc[:, 1]) * cam.height / 2 - 0.5
    pixels, depth = cam.project(points)
    np.testing.assert_allclose(pixels[:, 0], expected_row, atol=1e-7)
    np.testing.assert_allclose(pixels[:, 1], expected_col, atol=1e-7)
    np.testing.assert_allclose(depth, clip[:, 3], atol=1e-9)  # w = -z_camera = depth


def test_projection_scale_a_stud_is_about_3_px_wide() -> None:
    cam = Camera.default()
    assert 2.5 < 12.0 * cam.focal_px / cam.distance < 3.5  # a 12 LDU stud at 450 LDU


def test_jiggled_stays_within_bounds_and_is_deterministic() -> None:
    base = Camera.default(centre=(20.0, 8.0, -40.0))
    a = [base.jiggled(np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    rng = np.random.default_rng(11)
    jiggles = [base.jiggled(rng) for _ in range(200)]
    assert len(set(jiggles)) == 200
    for cam in jiggles:
        assert abs(cam.azimuth - base.azimuth) <= 0.1
        assert abs(cam.elevation - base.elevation) <= 0.1
        assert np.all(np.abs(np.subtract(cam.centre, base.centre)) <= 10.0)
        assert (cam.distance, cam.fov, cam.width) == (base.distance, base.fov, base.width)
    spread = np.array([[c.azimuth - base.azimuth, c.centre[0] - base.centre[0]] for c in jiggles])
    assert spread[:, 0].std() > 0.04 and spread[:, 1].std() > 4.0  # uniform, not stuck at zero
    wide = base.jiggled(np.random.default_rng(0), angle=0.5, offset=0.0)
    assert wide.centre == base.centre


def test_with_size_keeps_the_view() -> None:
    cam = Camera.default(centre=(0.0, 8.0, 0.0))
    big = cam.with_size(512, 512)
    assert (big.width, big.height) == (512, 512)
    np.testing.assert_array_equal(big.pose, cam.pose)
    point = np.array([[30.0, 0.0, -20.0]])
    small_px, _ = cam.project(point)
    big_px, _ = big.project(point)
    np.testing.assert_allclose((big_px + 0.5) / 512, (small_px + 0.5) / 128, atol=1e-12)


def test_cameras_are_hashable_values() -> None:
    assert Camera.default() == Camera.default()
    assert hash(Camera.default()) == hash(Camera.default())
    assert Camera.default() != Camera.default(width=64)
    with pytest.raises(ValueError):
        Camera.default(width=0)


def _is_orthogonal_rotation(frame: np.ndarray) -> bool:
    return bool(np.isclose(np.abs(ORTHOGONAL_ROTATIONS - frame).max(axis=(1, 2)), 0).any())


def test_axis_frame_of_the_default_camera() -> None:
    frame = Camera.default().axis_frame()
    # Right is a tie between -X and -Z at exactly 135 degrees; the documented tie-break picks -X.
    np.testing.assert_array_equal(frame, np.diag([-1.0, 1.0, -1.0]))
    assert np.linalg.det(frame) == pytest.approx(1.0)


def test_axis_frame_follows_the_camera() -> None:
    front = Camera(azimuth=0.0, elevation=0.3, distance=450.0, fov=1.0, centre=(0, 0, 0))
    np.testing.assert_array_equal(front.axis_frame(), np.eye(3))  # on +Z looking at -Z: right = +X
    side = Camera(azimuth=math.pi / 2, elevation=0.3, distance=450.0, fov=1.0, centre=(0, 0, 0))
    # On +X looking toward -X: right is -Z, backward is +X.
    np.testing.assert_array_equal(side.axis_frame(), np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]))
    top = Camera(azimuth=0.0, elevation=1.4, distance=450.0, fov=1.0, centre=(0, 0, 0))
    np.testing.assert_array_equal(top.axis_frame()[:, 2], [0, 1, 0])  # looking down: backward = up


def test_axis_frame_is_a_proper_axis_aligned_rotation_with_plus_y_up_under_jiggle() -> None:
    rng = np.random.default_rng(5)
    base = Camera.default()
    for _ in range(100):
        cam = base.jiggled(rng)
        frame = cam.axis_frame()
        assert _is_orthogonal_rotation(frame)
        assert np.linalg.det(frame) == pytest.approx(1.0)
        np.testing.assert_array_equal(frame[:, 1], [0.0, 1.0, 0.0])
        # Every column is the nearest axis to the camera's own direction (dot >= 1/sqrt(2) - eps).
        dots = np.einsum("ij,ij->j", frame, cam.rotation)
        assert np.all(dots > 0.5)


def test_camera_module_needs_no_gl() -> None:
    code = (
        "import sys, common.render, common.render.camera\n"
        "from common.render import Camera\n"
        "Camera.default().project([[0, 0, 0]])\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('pyrender', 'OpenGL')]\n"
        "assert not bad, bad\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, check=True, timeout=120)
