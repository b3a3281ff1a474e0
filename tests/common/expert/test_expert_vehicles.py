"""The expert on RC-Vehicles: far wheels rebuilt by proxy and translate plan; its snap-map predictions."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator

import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Mode, Phase, translation
from common.expert import expert as expert_module
from common.expert import lattice, visibility
from common.expert.expert import Expert
from common.expert.state import ExpertLabel, ExpertState
from common.metrics.matching import poses_match
from common.render.renderer import Renderer
from common.render.snapmap import snap_maps
from common.rollout.episode import rollout
from common.rollout.policy import ExpertPolicy
from common.scene import edits
from common.scene.scene import Scene

pytestmark = pytest.mark.egl

PROXY = "attach the brick where it can be translated into place"
LIFT = "lift the brick off to turn it on the lattice of its target"
PLAN = "move the brick along a translate plan to its target position"


@pytest.fixture(scope="module")
def env() -> Iterator[BreakAndMakeEnv]:
    environment = BreakAndMakeEnv(dataset="rc-v", split="test", max_steps=2048)
    yield environment
    environment.close()


def _snap_at(env: BreakAndMakeEnv, pixel: np.ndarray, stud: bool) -> tuple[int, int]:
    frame = env._current_frame()
    instance, snap = (frame.pos_snaps if stud else frame.neg_snaps)[int(pixel[0]), int(pixel[1])].tolist()
    return instance, snap


@pytest.mark.parametrize("index", [0, 1, 3, 6])
def test_expert_alone_rebuilds_vehicles_exactly(env: BreakAndMakeEnv, index: int) -> None:
    episode = rollout(env, ExpertPolicy(), seed=index, index=index)
    assert episode.solved, (index, episode)
    assert episode.scores.as_dict() == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0}


def test_far_wheel_is_rebuilt_by_proxy_lift_and_translate_plan_with_correct_masks(
    env: BreakAndMakeEnv,
) -> None:
    """Scene 2: a far wheel pin is hidden behind the chassis; every such label's masks are all correct."""
    rng = np.random.default_rng([0, 2])
    env.reset(seed=0, options={"index": 2})
    seen: dict[str, ExpertLabel] = {}
    terminated = False
    while not terminated:
        label = Expert().label(ExpertState.from_env(env), rng)
        assert label.valid, label.reason
        if label.reason in (PROXY, LIFT, PLAN) and label.reason not in seen:
            seen[label.reason] = label
            _check_masks(env, label)
        _, _, terminated, truncated, info = env.step(label.action)
        assert info["ok"], info
        assert not truncated
    assert set(seen) == {PROXY, LIFT, PLAN}


def _check_masks(env: BreakAndMakeEnv, label: ExpertLabel) -> None:
    """Every click pixel of the mask (with the drawn release) makes a legal, equally good action."""
    stud = label.action["button"] == 1
    release = label.action["release"]
    row, col = label.action["click"]
    assert label.click_mask[row, col]
    for pixel in np.argwhere(label.click_mask):
        click = _snap_at(env, pixel, stud)
        assert click[0] > 0
        if label.kind == "translate":
            axis, distance = translation(int(label.action["translation"]))
            frame = env.camera.axis_frame()
            assert edits.translate(env.scene, *click, axis, distance, frame, commit=False).ok
        elif label.reason == LIFT:
            # A release on the background: the brick is lifted above the scene, x and z kept.
            assert _snap_at(env, release, not stud) == (0, 0)
            result = edits.pick_and_place(env.scene, click, None, commit=False)
            assert result.ok and result.pose is not None
            np.testing.assert_allclose(result.pose[[0, 2], 3], env.scene[click[0]].pose[[0, 2], 3])
        else:
            place = _snap_at(env, release, not stud)
            assert edits.pick_and_place(env.scene, click, place, commit=False).ok
    if label.reason == LIFT:
        snap_map = env._current_frame().neg_snaps if stud else env._current_frame().pos_snaps
        np.testing.assert_array_equal(label.release_mask, snap_map[..., 0] == 0)


def test_place_visibility_prediction_matches_the_rendered_snap_maps(env: BreakAndMakeEnv) -> None:
    """For every brick, the vectorised prediction agrees with the env's maps once that brick is gone."""
    env.reset(seed=0, options={"index": 2})
    # The chassis with its axles and wheels only (no tyres), turned as the make phase rebuilds it:
    # the chassis' free studs hide the far wheel pins.
    frame = expert_module._Labeller(ExpertState.from_env(env), np.random.default_rng(0))._rebuild_frame()
    chassis = Scene()
    for inst in env.scene.instances():
        if inst.id == 1 or inst.shape.name.startswith(("axle", "wheel")):
            chassis.add(inst.shape, inst.color, frame @ inst.pose)
    camera = env.camera  # the camera of the whole vehicle, which the make phase keeps
    cloud = visibility.SnapCloud(chassis, camera)
    predicted = visibility.place_visibility(cloud)
    assert predicted and any(predicted.values()) and not all(predicted.values())
    renderer = Renderer(camera.width, camera.height)
    try:
        for brick, shown in predicted.items():
            places = list(chassis.connections.edges_of(brick).values())
            without = chassis.copy()
            without.remove(brick)
            rendered = renderer.render(without, camera)
            drawn = set()
            for snap_map in (rendered.pos_snaps, rendered.neg_snaps):
                drawn |= {(i, k) for i, k in snap_map.reshape(-1, 2).tolist()}
            assert shown == any(place in drawn for place in places), brick
            # The subset rasteriser used for hypothetical poses agrees too.
            assert any(cloud.visible(places, brick)) == shown, brick
    finally:
        renderer.close()


def test_rebuild_frame_is_where_the_make_phase_rebuilds_the_scene(env: BreakAndMakeEnv) -> None:
    rng = np.random.default_rng(0)
    env.reset(seed=0, options={"index": 3})
    labeller = expert_module._Labeller(ExpertState.from_env(env), rng)
    frame = labeller._rebuild_frame()
    original = env.scene.copy()
    while True:  # until four bricks are back in place
        label = Expert().label(ExpertState.from_env(env), rng)
        if env.phase == Phase.MAKE and len(env.scene) == 4 and label.kind == "pop":
            break
        env.step(label.action)
    for rebuilt in env.scene.instances():
        assert any(
            poses_match(inst.shape.class_id, frame @ inst.pose, rebuilt.pose)
            for inst in original.instances()
            if inst.shape.class_id == rebuilt.shape.class_id
        ), rebuilt


def test_translate_lattice_move_counts() -> None:
    moves = lattice.fewest_moves
    assert moves(np.zeros(3)) == 0
    assert moves(np.array([72.0, 0.0, 0.0])) == 2  # 80 - 8
    assert moves(np.array([60.0, 0.0, 0.0])) == 2  # 80 - 20, not 48 + 8 + ...
    assert moves(np.array([4.0, -8.0, 0.0])) == 3  # 24 - 20, then -8
    assert moves(np.array([2.0, 0.0, 0.0])) is None
    assert moves(np.array([0.0, 1.0, 0.0])) is None


def test_labels_without_a_camera_fall_back_to_plain_top_down_order(env: BreakAndMakeEnv) -> None:
    env.reset(seed=0, options={"index": 0})
    state = ExpertState.from_env(env)
    blind = ExpertState(**{**state.__dict__, "camera": None})
    label = Expert().label(blind, np.random.default_rng(0))
    assert label.valid and label.action["mode"] == Mode.DISASSEMBLE


@pytest.mark.parametrize("distance", [450.0, 60.0])
def test_disc_pixels_follow_the_snap_map_rasteriser(env: BreakAndMakeEnv, distance: float) -> None:
    """The expert's copy of the disc rule covers exactly the pixels snap_maps draws for a lone snap."""
    env.reset(seed=0, options={"index": 0})
    camera = dataclasses.replace(env.camera, distance=distance)  # 60: close up, some snaps behind
    cloud = visibility.SnapCloud(env.scene, camera)
    pix, _, owner = visibility.disc_pixels(camera, cloud.rows_cols, cloud.depth)
    for row in range(0, len(cloud.instance), 7):
        pos_map, neg_map = snap_maps(
            camera, cloud.positions[row : row + 1], cloud.polarity[row : row + 1], cloud.labels[row : row + 1]
        )
        drawn = (pos_map if cloud.polarity[row] > 0 else neg_map)[..., 0].reshape(-1) > 0
        assert set(pix[owner == row].tolist()) == set(np.flatnonzero(drawn).tolist()), row
