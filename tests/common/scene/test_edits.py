from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from common.bricks.catalog import RC_SHAPES, shape_by_name
from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rot_x, rot_y, rotation_index, transform
from common.bricks.shape import Polarity
from common.scene import edits
from common.scene.edits import FLOAT_OFFSET, LIFT_STEP, TRANSLATE_DISTANCES, EditResult
from common.scene.scene import WORLD_LIMIT, Scene, world_bounds


def at(x: float, y: float, z: float, quarter: int = 0) -> np.ndarray:
    return transform(rot_y(quarter), np.array([x, y, z], dtype=np.float64))


def first(shape_name: str, polarity: Polarity, axis: int = 1) -> int:
    shape = shape_by_name(shape_name)
    return next(s.index for s in shape.snaps if s.polarity == polarity and s.axis[axis] == 1)


def stud(shape_name: str) -> int:
    return first(shape_name, Polarity.STUD)


def anti(shape_name: str) -> int:
    return first(shape_name, Polarity.ANTI_STUD)


def assert_fails(scene: Scene, edit: Callable[[], EditResult], code: str, reason: str = "") -> EditResult:
    """Run an edit that must fail: the right code, falsy, and the scene exactly as before."""
    before, version = scene.assembly(), scene.version
    poses = {inst.id: inst.pose.copy() for inst in scene}
    result = edit()
    assert not result.ok and not result, result
    assert result.code == code, result
    assert result.reason and reason in result.reason, result
    assert result.instance is None
    assert scene.version == version
    assert scene.assembly().equals(before)
    assert all(np.array_equal(scene[i].pose, p) for i, p in poses.items())
    return result


def assert_ok(scene: Scene, result: EditResult, version: int) -> None:
    assert result.ok and result, result
    assert result.code == "ok" and result.reason == ""
    assert scene.version > version
    for inst in scene:  # an edit never creates interpenetration
        assert scene.collision.static_hit(inst.shape, inst.pose, ignore=inst.id) is None


def tower() -> Scene:
    """A 2x4 brick with a second one on top and a third beside it."""
    scene = Scene()
    b = shape_by_name("brick_2x4")
    scene.add(b, 1, np.eye(4))
    scene.add(b, 4, at(0, 24, 0))
    scene.add(b, 14, at(80, 0, 0))
    return scene


# ------------------------------------------------------------------------- insert


def test_insert_into_empty_scene_at_origin() -> None:
    scene = Scene()
    result = edits.insert(scene, shape_by_name("wing_3x6_right"), 4)
    assert_ok(scene, result, 0)
    assert result.instance == 1
    assert np.array_equal(scene[1].pose, np.eye(4))
    assert scene[1].color == 4


def expected_float_y(bottom_local: float, top: float, base_y: float = 0.0) -> float:
    y = base_y + LIFT_STEP
    while y + bottom_local <= top:
        y += LIFT_STEP
    return y + FLOAT_OFFSET


@pytest.mark.parametrize("height", [1, 2, 5])
def test_insert_floats_above_in_24_steps_plus_48(height: int) -> None:
    scene = Scene()
    b = shape_by_name("brick_2x2")
    for level in range(height):
        scene.add(b, 1, at(40, 24 * level, 0))
    top = scene.bounds()[1, 1]  # studs of the top brick
    assert top == 24 * (height - 1) + 4
    plate = shape_by_name("plate_2x4")
    version = scene.version
    result = edits.insert(scene, plate, 7)
    assert_ok(scene, result, version)
    pose = scene[result.instance].pose
    assert np.array_equal(pose[:3, :3], np.eye(3))
    assert np.array_equal(plate.snaps[0].position, [-30.0, 0.0, -10.0])
    assert pose[0, 3] == 30.0 and pose[2, 3] == 10.0  # the first stud lands on x = z = 0
    assert pose[1, 3] == expected_float_y(-8.0, top)
    assert (pose[1, 3] - FLOAT_OFFSET) % LIFT_STEP == 0
    gap = world_bounds(plate, pose)[0, 1] - top
    assert FLOAT_OFFSET < gap <= FLOAT_OFFSET + LIFT_STEP
    assert scene.connections.edges_of(result.instance) == {}  # floating: not connected


def test_insert_one_brick_scene_worked_example() -> None:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))  # top (studs) at y = 4
    result = edits.insert(scene, shape_by_name("plate_1x1"), 1)
    # One 24 step puts the plate's bottom at 16 > 4; then 48 more.
    assert np.array_equal(scene[result.instance].pose, at(0, 72, 0))


@pytest.mark.parametrize("name", [*RC_SHAPES, "brick_2x4", "plate_1x1"])
def test_insert_puts_the_first_vertical_snap_on_the_vertical_axis(name: str) -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_4x4"), 1, at(200, 0, 200))
    shape = shape_by_name(name)
    result = edits.insert(scene, shape, 1)
    assert result.ok
    pose = scene[result.instance].pose
    vertical = next(s for s in shape.snaps if abs(s.axis[1]) > 0.999)
    world = pose @ vertical.frame
    assert world[0, 3] == 0.0 and world[2, 3] == 0.0
    if name == "bracket_1x2_1x4":
        assert pose[0, 3] == 10.0  # its first snap sits at x = -10


def test_insert_reuses_lowest_free_id() -> None:
    scene = tower()
    scene.remove(2)
    result = edits.insert(scene, shape_by_name("plate_1x2"), 1)
    assert result.instance == 2


def test_insert_out_of_world_fails() -> None:
    scene = Scene()
    b = shape_by_name("brick_2x2")
    scene.add(b, 1, at(0, WORLD_LIMIT - 60, 0))
    assert_fails(scene, lambda: edits.insert(scene, shape_by_name("plate_1x1"), 1), "out_of_world")


# ------------------------------------------------------------------------- remove


def test_remove_success() -> None:
    scene = tower()
    version = scene.version
    result = edits.remove(scene, 2, anti("brick_2x4"))  # the top brick lifts off
    assert_ok(scene, result, version)
    assert result.instance == 2
    assert 2 not in scene and len(scene) == 2
    assert scene.edges() == []


def test_remove_downward_is_free_when_nothing_is_below() -> None:
    scene = tower()
    assert edits.remove(scene, 1, stud("brick_2x4")).ok  # slides down, out from under the top brick


def test_remove_blocked_by_brick_above() -> None:
    scene = tower()
    result = assert_fails(scene, lambda: edits.remove(scene, 1, anti("brick_2x4")), "blocked", "brick 2")
    assert "brick 1 cannot slide out" in result.reason


def test_remove_not_blocked_by_brick_beside() -> None:
    scene = tower()
    for snap in range(len(scene[3].shape.snaps)):
        trial = scene.copy()
        assert edits.remove(trial, 3, snap).ok, snap


@pytest.mark.parametrize("bad_id", [0, 4, -1, 99])
def test_remove_bad_id(bad_id: int) -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.remove(scene, bad_id, 0), "no_instance", str(bad_id))


@pytest.mark.parametrize("bad_snap", [-1, 16, 1000])
def test_remove_bad_snap(bad_snap: int) -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.remove(scene, 2, bad_snap), "bad_snap", str(bad_snap))


# ------------------------------------------------------------------------- pick and place


def test_pick_and_place_mates_the_snaps() -> None:
    scene = Scene()
    base = scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))
    moving = scene.add(shape_by_name("plate_2x2"), 4, at(300, 100, 0))
    b, p = shape_by_name("brick_2x4"), shape_by_name("plate_2x2")
    target_stud = 0  # (-30, 0, -10): the 2x2 covers x in [-40, 0]
    pick_snap = anti("plate_2x2")
    version = scene.version
    result = edits.pick_and_place(scene, (moving, pick_snap), (base, target_stud))
    assert_ok(scene, result, version)
    assert result.instance == moving
    pose = scene[moving].pose
    placed = pose @ p.snaps[pick_snap].frame
    assert np.allclose(placed[:3, 3], b.snaps[target_stud].position)
    assert np.allclose(placed[:3, 1], [0, 1, 0])
    assert (base, moving, target_stud, pick_snap) in scene.edges()
    assert len(scene.connections.edges_of(moving)) == 4  # the 2x2 sits fully on the 2x4
    assert scene.components() == [{base, moving}]


def test_pick_and_place_prefers_the_current_orientation() -> None:
    # An asymmetric wing turned a quarter keeps that turn when all four rolls are free.
    for quarter in range(4):
        scene = Scene()
        base = scene.add(shape_by_name("plate_4x6"), 1, np.eye(4))
        wing = scene.add(shape_by_name("wing_2x3_right"), 2, at(300, 100, 0, quarter))
        result = edits.pick_and_place(scene, (wing, anti("wing_2x3_right")), (base, 10))
        assert result.ok, result
        assert np.array_equal(scene[wing].pose[:3, :3], rot_y(quarter))


def test_pick_and_place_falls_back_to_the_next_closest_roll() -> None:
    scene = Scene()
    base = scene.add(shape_by_name("plate_4x4"), 1, np.eye(4))
    corner = next(s.index for s in scene[base].shape.snaps if np.array_equal(s.position, [-30, 0, -30]))
    scene.add(shape_by_name("brick_1x1"), 1, at(30, 24, -30))  # blocks the unturned roll
    plate = scene.add(shape_by_name("plate_1x4"), 1, at(0, 200, 200))
    pick = anti("plate_1x4")  # local x = -30
    assert np.array_equal(scene[plate].shape.snaps[pick].position, [-30, -8, 0])
    candidates = edits.place_candidates(scene, (plate, pick), (base, corner))
    assert isinstance(candidates, list) and len(candidates) == 4
    assert [rotation_index(c[:3, :3]) for c in candidates] == [
        rotation_index(rot_y(k)) for k in (0, 1, 3, 2)
    ]  # closest first, ties in roll order
    result = edits.pick_and_place(scene, (plate, pick), (base, corner))
    assert result.ok, result
    assert np.array_equal(scene[plate].pose[:3, :3], rot_y(1))  # the first free roll after the blocked one


def test_pick_and_place_blocked_at_source() -> None:
    scene = tower()
    scene.add(shape_by_name("plate_2x2"), 1, at(300, 0, 0))
    # Brick 1 has brick 2 on top: it cannot leave upward along an anti-stud.
    assert_fails(
        scene,
        lambda: edits.pick_and_place(scene, (1, anti("brick_2x4")), (4, 0)),
        "blocked",
        "from its position",
    )
    assert_fails(scene, lambda: edits.pick_and_place(scene, (1, anti("brick_2x4")), None), "blocked")


def test_pick_and_place_blocked_at_destination() -> None:
    scene = tower()
    free = scene.add(shape_by_name("plate_2x2"), 1, at(300, 0, 0))
    # Brick 1's studs are all under brick 2: every roll collides with it.
    result = assert_fails(
        scene, lambda: edits.pick_and_place(scene, (free, anti("plate_2x2")), (1, 0)), "blocked", "brick 2"
    )
    assert "no collision-free roll" in result.reason


def test_pick_and_place_out_of_world() -> None:
    scene = Scene()
    # A plate whose studs reach the world's ceiling: anything on top of it would leave the world.
    edge = scene.add(shape_by_name("plate_1x1"), 1, at(0, WORLD_LIMIT - 4, 0))
    moving = scene.add(shape_by_name("plate_2x2"), 1, at(100, 0, 0))
    assert_fails(
        scene, lambda: edits.pick_and_place(scene, (moving, anti("plate_2x2")), (edge, 0)), "out_of_world"
    )


def test_pick_and_place_incompatible_polarity() -> None:
    scene = tower()
    assert_fails(
        scene,
        lambda: edits.pick_and_place(scene, (3, stud("brick_2x4")), (2, 0)),
        "incompatible",
        "cannot mate",
    )
    assert_fails(
        scene,
        lambda: edits.pick_and_place(scene, (2, anti("brick_2x4")), (3, 8)),
        "incompatible",
        "cannot mate",
    )


def test_pick_and_place_onto_itself() -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.pick_and_place(scene, (2, anti("brick_2x4")), (2, 0)), "self")


@pytest.mark.parametrize(
    "pick, place, code",
    [
        ((9, 0), (1, 0), "no_instance"),
        ((2, 99), (1, 0), "bad_snap"),
        ((2, 8), (9, 0), "no_instance"),  # a valid pick with a bad place is still rejected cleanly
        ((2, 8), (3, -1), "bad_snap"),
        ((2, 8), (3, 16), "bad_snap"),
    ],
)
def test_pick_and_place_bad_arguments(pick: tuple[int, int], place: tuple[int, int], code: str) -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.pick_and_place(scene, pick, place), code)


def test_release_on_background_lifts_above_the_scene() -> None:
    scene = tower()
    version = scene.version
    before = scene[3].pose.copy()
    result = edits.pick_and_place(scene, (3, anti("brick_2x4")), None)
    assert_ok(scene, result, version)
    after = scene[3].pose
    assert np.array_equal(after[:3, :3], before[:3, :3])
    assert after[0, 3] == before[0, 3] and after[2, 3] == before[2, 3]
    top = scene.bounds(exclude=3)[1, 1]
    assert after[1, 3] == expected_float_y(-24.0, top, before[1, 3])
    assert world_bounds(scene[3].shape, after)[0, 1] - top > FLOAT_OFFSET
    assert scene.connections.edges_of(3) == {}


def test_release_on_background_of_the_only_brick_keeps_it() -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_2x2"), 1, at(20, 8, 20))
    result = edits.pick_and_place(scene, (1, 0), None)
    assert result.ok
    assert np.array_equal(scene[1].pose, at(20, 8, 20))


def test_place_candidates_order_and_failures() -> None:
    scene = tower()
    poses = edits.place_candidates(scene, (3, anti("brick_2x4")), (2, 0))
    assert isinstance(poses, list)
    assert [rotation_index(p[:3, :3]) for p in poses] == [rotation_index(rot_y(k)) for k in (0, 1, 3, 2)]
    bad = edits.place_candidates(scene, (3, 0), (3, 8))
    assert isinstance(bad, EditResult) and bad.code == "self"


# ------------------------------------------------------------------------- rotate


@pytest.mark.parametrize("index", range(24))
def test_rotate_about_a_snap_is_exact_and_axis_aligned(index: int) -> None:
    scene = Scene()
    scene.add(shape_by_name("bracket_1x2_1x4"), 1, at(100, 200, -100, 1))
    snap = 3  # a side stud: its frame is turned, so the pivot frame is non-trivial
    pivot_before = scene[1].pose @ scene[1].shape.snaps[snap].frame
    version = scene.version
    result = edits.rotate(scene, 1, snap, ORTHOGONAL_ROTATIONS[index])
    assert_ok(scene, result, version)
    pose = scene[1].pose
    rotation_index(pose[:3, :3], atol=0.0)  # exactly one of the 24
    assert np.array_equal(pose[:3, 3], np.round(pose[:3, 3]))  # exact lattice entries
    assert np.array_equal(pose[3], [0, 0, 0, 1])
    pivot_after = pose @ scene[1].shape.snaps[snap].frame
    assert np.array_equal(pivot_after[:3, 3], pivot_before[:3, 3])  # the clicked snap stays put
    # The rotation acts in the snap frame: R_after = R_before @ R_snap @ R @ R_snap^T.
    r_snap = scene[1].shape.snaps[snap].frame[:3, :3]
    expected = rot_y(1) @ r_snap @ ORTHOGONAL_ROTATIONS[index] @ r_snap.T
    assert np.array_equal(pose[:3, :3], expected)


def test_rotate_in_a_given_frame() -> None:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))
    s0 = shape_by_name("brick_2x4").snaps[0].position  # (-30, 0, -10)
    result = edits.rotate(scene, 1, 0, rot_x(1), frame=rot_y(1))
    assert result.ok, result
    # A rotation about the frame's x axis, which is world -z: rot_y(1) @ rot_x(1) @ rot_y(1)^T.
    expected = rot_y(1) @ rot_x(1) @ rot_y(1).T
    assert np.array_equal(scene[1].pose[:3, :3], expected)
    assert np.array_equal(scene[1].pose[:3, :3] @ s0 + scene[1].pose[:3, 3], s0)


@pytest.mark.parametrize(
    "bad",
    [
        np.diag([-1.0, 1.0, 1.0]),
        np.full((3, 3), np.nan),
        np.eye(4),
        np.array([[np.cos(0.5), -np.sin(0.5), 0], [np.sin(0.5), np.cos(0.5), 0], [0, 0, 1]]),
        np.eye(3) * 2,
    ],
)
def test_rotate_bad_rotation_matrix(bad: np.ndarray) -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.rotate(scene, 2, 0, bad), "bad_argument", "axis-aligned")


def test_rotate_blocked_before_moving() -> None:
    scene = tower()
    assert_fails(
        scene, lambda: edits.rotate(scene, 1, anti("brick_2x4"), rot_y(2)), "blocked", "before moving"
    )


def test_rotate_blocked_at_destination() -> None:
    scene = tower()
    # Brick 3 (beside) turned a quarter about its corner stud swings into brick 1.
    corner = next(
        s.index
        for s in scene[3].shape.snaps
        if s.polarity == Polarity.STUD and np.array_equal(s.position, [-30, 0, -10])
    )
    # rot_y(3) maps +x to +z: the brick swings over x in [20, 60], z in [-20, 60], into brick 1.
    assert_fails(scene, lambda: edits.rotate(scene, 3, corner, rot_y(3)), "blocked", "at the destination")
    trial = scene.copy()
    assert edits.rotate(trial, 3, corner, rot_y(1)).ok  # the other way swings into free space


def test_rotate_bad_snap_and_id() -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.rotate(scene, 9, 0, np.eye(3)), "no_instance")
    assert_fails(scene, lambda: edits.rotate(scene, 2, 16, np.eye(3)), "bad_snap")


# ------------------------------------------------------------------------- translate


@pytest.mark.parametrize("distance", [d * s for d in TRANSLATE_DISTANCES for s in (1, -1)])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_translate_each_distance(distance: float, axis: int) -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_2x2"), 1, at(20, 8, 20))
    version = scene.version
    result = edits.translate(scene, 1, 0, axis, distance)
    assert_ok(scene, result, version)
    expected = np.array([20.0, 8.0, 20.0])
    expected[axis] += distance
    assert np.array_equal(scene[1].pose[:3, 3], expected)
    assert np.array_equal(scene[1].pose[:3, :3], np.eye(3))


def test_translate_in_a_given_frame() -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_2x2"), 1, np.eye(4))
    result = edits.translate(scene, 1, 0, 0, 20.0, frame=rot_y(1))  # frame x axis = world -z
    assert result.ok
    assert np.array_equal(scene[1].pose[:3, 3], [0.0, 0.0, -20.0])


def test_translate_connects_and_disconnects() -> None:
    scene = tower()
    assert len(scene.connections.edges_of(2)) == 8
    assert edits.translate(scene, 2, anti("brick_2x4"), 0, 20.0).ok
    # Now on 6 studs of brick 1 and 2 of brick 3 (beside brick 1, at the same height).
    assert scene.connections.neighbours(2) == {1, 3}
    assert len(scene.connections.edges_of(2)) == 8
    assert edits.translate(scene, 2, anti("brick_2x4"), 0, 80.0).ok
    assert scene.connections.neighbours(2) == {3}
    assert edits.translate(scene, 2, anti("brick_2x4"), 1, 48.0).ok
    assert scene.connections.edges_of(2) == {}


@pytest.mark.parametrize("axis", [-1, 3, 4])
def test_translate_bad_axis(axis: int) -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.translate(scene, 2, 0, axis, 20.0), "bad_argument", "axis")


@pytest.mark.parametrize("distance", [0.0, 1.0, 10.0, 21.0, 100.0, -7.0, float("nan"), float("inf")])
def test_translate_bad_distance(distance: float) -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.translate(scene, 2, 0, 0, distance), "bad_argument", "distance")


def test_translate_collision_at_destination() -> None:
    scene = tower()
    free = scene.add(shape_by_name("brick_2x4"), 1, at(-80, 0, 0))  # touching brick 1's left side
    assert_fails(
        scene, lambda: edits.translate(scene, free, anti("brick_2x4"), 0, 20.0), "blocked", "brick 1"
    )
    assert edits.translate(scene, free, anti("brick_2x4"), 0, -20.0).ok


def test_translate_blocked_at_source() -> None:
    scene = tower()
    assert_fails(
        scene, lambda: edits.translate(scene, 1, anti("brick_2x4"), 2, 80.0), "blocked", "before moving"
    )


def test_translate_out_of_world() -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_2x2"), 1, at(WORLD_LIMIT - 40, 8, 0))
    assert_fails(scene, lambda: edits.translate(scene, 1, 0, 0, 24.0), "out_of_world", "world")
    assert edits.translate(scene, 1, 0, 0, 20.0).ok  # exactly at the limit is inside
    assert_fails(scene, lambda: edits.translate(scene, 1, 0, 0, 8.0), "out_of_world")


def test_translate_bad_snap_and_id() -> None:
    scene = tower()
    assert_fails(scene, lambda: edits.translate(scene, 0, 0, 0, 20.0), "no_instance")
    assert_fails(scene, lambda: edits.translate(scene, 2, -1, 0, 20.0), "bad_snap")


def test_mating_poses_put_the_snap_on_the_frame_in_four_rolls_closest_first() -> None:
    brick = shape_by_name("brick_2x4")
    snap = int(np.flatnonzero(brick.snap_polarities == Polarity.ANTI_STUD)[0])
    target = transform(rot_y(1), np.array([20.0, 24.0, -40.0]))
    current = transform(rot_y(3))
    poses = edits.mating_poses(brick, snap, target, current)
    assert len(poses) == 4
    local = brick.snaps[snap].frame
    for pose in poses:  # the snap's frame lands on the target, rolled about its axis
        placed = pose @ local
        np.testing.assert_allclose(placed[:3, 3], target[:3, 3], atol=1e-9)
        np.testing.assert_allclose(placed[:3, 1], target[:3, 1], atol=1e-9)
    rolls = {rotation_index(p[:3, :3]) for p in poses}
    assert len(rolls) == 4
    closeness = [float(np.trace(current[:3, :3].T @ p[:3, :3])) for p in poses]
    assert closeness == sorted(closeness, reverse=True)
    assert rotation_index(poses[0][:3, :3]) == rotation_index(current[:3, :3])
