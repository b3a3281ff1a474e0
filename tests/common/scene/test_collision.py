from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import all_shapes, shape_by_name
from common.bricks.rotations import rot_x, rot_y, transform
from common.bricks.shape import CLEARANCE, COLLISION_MARGIN, Polarity
from common.scene.collision import CollisionWorld, swept_elements
from common.scene.scene import Scene


def at(x: float, y: float, z: float, quarter: int = 0) -> np.ndarray:
    return transform(rot_y(quarter), np.array([x, y, z], dtype=np.float64))


def world_with(*placed: tuple[str, np.ndarray]) -> CollisionWorld:
    world = CollisionWorld()
    for i, (name, pose) in enumerate(placed, start=1):
        world.add(i, shape_by_name(name), pose)
    return world


BRICK = "brick_2x4"  # 80 along x, 40 along z, body y in [-24, 0]


# ------------------------------------------------------------------------- static


@pytest.mark.parametrize(
    "pose",
    [
        at(80, 0, 0),  # side by side along x
        at(-80, 0, 0),
        at(0, 0, 40),  # side by side along z
        at(0, 0, -40),
        at(80, 0, 40),  # edge to edge
        at(0, 24, 0),  # stacked (the studs sit in the upper brick's hollow underside)
        at(0, -24, 0),  # below
        at(20, 24, 20),  # offset stack
        at(60, 0, 0, quarter=1),  # turned: x in [40, 80]
        at(0, 24, 0, quarter=1),
    ],
)
def test_touching_is_allowed(pose: np.ndarray) -> None:
    world = world_with((BRICK, np.eye(4)))
    assert world.static_hit(shape_by_name(BRICK), pose) is None


@pytest.mark.parametrize("overlap", [1.0, 2.0, 8.0, 20.0])
@pytest.mark.parametrize("axis", [0, 1, 2])
def test_overlap_of_one_ldu_or_more_is_rejected(overlap: float, axis: int) -> None:
    world = world_with((BRICK, np.eye(4)))
    touching = {0: 80.0, 1: 24.0, 2: 40.0}[axis]
    for sign in (1, -1):
        offset = np.zeros(3)
        offset[axis] = sign * (touching - overlap)
        assert world.static_hit(shape_by_name(BRICK), at(*offset)) == 1
        offset[axis] = sign * touching
        assert world.static_hit(shape_by_name(BRICK), at(*offset)) is None


def test_half_ldu_overlap_is_tolerated_by_the_margin() -> None:
    # Each element is shrunk by COLLISION_MARGIN, so overlaps under 2 * margin are not collisions.
    world = world_with((BRICK, np.eye(4)))
    assert COLLISION_MARGIN == 0.5
    assert world.static_hit(shape_by_name(BRICK), at(79.5, 0, 0)) is None
    assert world.static_hit(shape_by_name(BRICK), at(0, 23.5, 0)) is None


def test_rotated_overlap_is_rejected() -> None:
    world = world_with((BRICK, np.eye(4)))
    assert world.static_hit(shape_by_name(BRICK), at(50, 0, 0, quarter=1)) == 1
    # A brick lying on its side, pushed into the first one.
    on_side = transform(rot_x(1), np.array([0.0, 0.0, 30.0]))
    assert world.static_hit(shape_by_name(BRICK), on_side) == 1


def test_ignore_and_which_instance_is_reported() -> None:
    world = world_with((BRICK, np.eye(4)), (BRICK, at(120, 0, 0)))  # x in [-40, 40] and [80, 160]
    b = shape_by_name(BRICK)
    assert world.static_hit(b, np.eye(4)) == 1
    assert world.static_hit(b, np.eye(4), ignore=1) is None
    assert world.static_hit(b, at(120, 0, 0)) == 2
    assert world.static_hit(b, at(120, 0, 0), ignore=1) == 2
    assert world.static_hit(b, at(60, 0, 0)) in (1, 2)  # x in [20, 100] overlaps both
    assert world.static_hit(b, at(60, 0, 0), ignore=1) == 2
    assert world.static_hit(b, at(60, 0, 0), ignore=2) == 1


def test_world_add_remove_move_clear() -> None:
    b = shape_by_name(BRICK)
    world = CollisionWorld()
    world.add(7, b, np.eye(4))
    with pytest.raises(ValueError, match="already"):
        world.add(7, b, at(500, 0, 0))
    assert world.static_hit(b, np.eye(4)) == 7
    world.move(7, at(300, 0, 0))
    assert world.static_hit(b, np.eye(4)) is None
    assert world.static_hit(b, at(300, 0, 0)) == 7
    world.remove(7)
    assert world.static_hit(b, at(300, 0, 0)) is None
    world.add(7, b, np.eye(4))  # the id is free again
    world.add(8, b, at(0, 100, 0))
    world.clear()
    assert world.static_hit(b, np.eye(4)) is None
    assert world.static_hit(b, at(0, 100, 0)) is None


def test_many_moves_keep_the_broadphase_consistent() -> None:
    rng = np.random.default_rng(0)
    b = shape_by_name("plate_2x2")
    world = CollisionWorld()
    poses = {}
    for i in range(1, 21):
        poses[i] = at(100 * i, 0, 0)
        world.add(i, b, poses[i])
    for _ in range(300):
        i = int(rng.integers(1, 21))
        poses[i] = at(*(rng.integers(-30, 31, 3) * [40, 8, 40]))
        world.move(i, poses[i])
        j = int(rng.integers(1, 21))
        hit = world.static_hit(b, poses[j], ignore=j)
        expected = {
            k
            for k, p in poses.items()
            if k != j and np.array_equal(p[:3, 3], poses[j][:3, 3])  # same cell: the only way to overlap
        }
        assert (hit is None) == (not expected)
        if hit is not None:
            assert hit in expected


# ------------------------------------------------------------------------- wedges


# wing_3x6_right (54383) in the catalog frame: straight edge at x = -30, its cut edge from (-10, -60) to
# (30, 60); 1x1 cells on its stud lattice (x in {-20, 0, 20, ...}, z odd multiples of 10).
@pytest.mark.parametrize(
    "cell, hits",
    [
        ((20, -30), False),  # beyond the cut edge, inside the wing's bounding box
        ((20, -10), False),  # touches the cut edge at one corner only
        ((20, 30), True),  # straddles the cut edge
        ((0, -30), True),
        ((-20, 10), True),  # a full cell of the wing
        ((40, 10), False),  # beside the wing
    ],
)
def test_wing_collides_along_its_diagonal(cell: tuple[int, int], hits: bool) -> None:
    world = world_with(("wing_3x6_right", np.eye(4)))
    brick = shape_by_name("brick_1x1")
    pose = at(cell[0], 0, cell[1])
    assert (world.static_hit(brick, pose) == 1) is hits
    # The same, with the wing as the query and the 1x1 in the world.
    other = world_with(("brick_1x1", pose))
    assert (other.static_hit(shape_by_name("wing_3x6_right"), np.eye(4)) == 1) is hits


@pytest.mark.parametrize("quarter", [0, 1, 2, 3])
def test_turned_wing_diagonal(quarter: int) -> None:
    r = rot_y(quarter)
    world = CollisionWorld()
    world.add(1, shape_by_name("wing_3x6_right"), transform(r))
    brick = shape_by_name("brick_1x1")
    beyond, straddle = r @ [20.0, 0.0, -30.0], r @ [20.0, 0.0, 30.0]
    assert world.static_hit(brick, transform(translation=beyond)) is None
    assert world.static_hit(brick, transform(translation=straddle)) == 1


def test_wing_slide_is_blocked_only_by_bricks_over_the_wing() -> None:
    wing = shape_by_name("wing_3x6_right")
    up_snap = next(s.index for s in wing.snaps if s.polarity == Polarity.ANTI_STUD)  # leaves along +y
    for cell, blocks in (((20, -30), False), ((20, 30), True), ((-20, 10), True)):
        world = world_with(("wing_3x6_right", np.eye(4)), ("brick_1x1", at(cell[0], 40, cell[1])))
        assert (world.slide_hit(wing, np.eye(4), up_snap, ignore=1) == 2) is blocks, cell


# ------------------------------------------------------------------------- motion rule


def stacked_world() -> tuple[CollisionWorld, dict[str, int]]:
    """A brick with one brick on top and one beside it."""
    world = world_with((BRICK, np.eye(4)), (BRICK, at(0, 24, 0)), (BRICK, at(80, 0, 0)))
    return world, {"base": 1, "above": 2, "beside": 3}


def test_removal_blocked_by_a_brick_above() -> None:
    world, ids = stacked_world()
    b = shape_by_name(BRICK)
    anti = next(s.index for s in b.snaps if s.polarity == Polarity.ANTI_STUD)
    stud = next(s.index for s in b.snaps if s.polarity == Polarity.STUD)
    assert np.array_equal(b.snaps[anti].release_direction, [0, 1, 0])
    assert np.array_equal(b.snaps[stud].release_direction, [0, -1, 0])
    # Up is blocked by the brick above; down is free.
    assert world.slide_hit(b, np.eye(4), anti, ignore=ids["base"]) == ids["above"]
    assert world.slide_hit(b, np.eye(4), stud, ignore=ids["base"]) is None
    # The top brick leaves upward freely, and is blocked going down by the base.
    assert world.slide_hit(b, at(0, 24, 0), anti, ignore=ids["above"]) is None
    assert world.slide_hit(b, at(0, 24, 0), stud, ignore=ids["above"]) == ids["base"]


def test_removal_not_blocked_by_a_brick_beside() -> None:
    world, ids = stacked_world()
    b = shape_by_name(BRICK)
    anti = next(s.index for s in b.snaps if s.polarity == Polarity.ANTI_STUD)
    for snap in range(len(b.snaps)):
        direction = b.snaps[snap].release_direction
        hit = world.slide_hit(b, at(80, 0, 0), snap, ignore=ids["beside"])
        assert hit is None, (snap, direction)
    assert world.slide_hit(b, at(80, 24, 0), anti) is None  # nothing above the beside brick


@pytest.mark.parametrize("top, blocked", [(72.0, True), (75.0, True), (76.0, False), (80.0, False)])
def test_slide_length_is_thickness_plus_clearance(top: float, blocked: bool) -> None:
    # brick_2x4 is 28 LDU thick with studs: it must slide 28 + 24 = 52 LDU, up to y = 52 for its body.
    b = shape_by_name(BRICK)
    assert b.extent_along(np.array([0.0, 1.0, 0.0])) + CLEARANCE == 52.0
    world = world_with((BRICK, np.eye(4)), (BRICK, at(0, top, 0)))
    anti = next(s.index for s in b.snaps if s.polarity == Polarity.ANTI_STUD)
    assert (world.slide_hit(b, np.eye(4), anti, ignore=1) == 2) is blocked


def test_side_stud_slides_horizontally() -> None:
    bracket = shape_by_name("bracket_1x2_1x4")
    side = next(s.index for s in bracket.snaps if s.axis[2] == -1)
    assert np.array_equal(bracket.snaps[side].release_direction, [0, 0, 1])
    # Bracket spans z in [-18, 10]: it slides 28 + 24 = 52 towards +z, its body up to z = 62.
    near = world_with(("bracket_1x2_1x4", np.eye(4)), ("brick_1x1", at(0, 0, 70)))
    far = world_with(("bracket_1x2_1x4", np.eye(4)), ("brick_1x1", at(0, 0, 76)))
    assert near.slide_hit(bracket, np.eye(4), side, ignore=1) == 2
    assert far.slide_hit(bracket, np.eye(4), side, ignore=1) is None
    top = next(s.index for s in bracket.snaps if s.axis[1] == 1 and s.polarity == Polarity.STUD)
    assert near.slide_hit(bracket, np.eye(4), top, ignore=1) is None  # going down misses the brick


def test_slide_includes_the_start_pose() -> None:
    world = world_with((BRICK, np.eye(4)))
    b = shape_by_name(BRICK)
    for snap in range(len(b.snaps)):
        assert world.slide_hit(b, at(20, 0, 0), snap) == 1


@pytest.mark.parametrize("shape", all_shapes(), ids=lambda s: s.name)
def test_swept_elements_contain_the_static_ones(shape: object) -> None:
    from common.bricks.shape import BrickShape

    assert isinstance(shape, BrickShape)
    for snap in shape.snaps:
        swept = swept_elements(shape, snap.index)
        assert len(swept) == len(shape.collision)
        d = snap.release_direction
        length = shape.extent_along(d) + CLEARANCE
        for element, moved in zip(shape.collision, swept, strict=True):
            lo, hi = moved.vertices.min(axis=0), moved.vertices.max(axis=0)
            for v in (element.vertices, element.vertices + d * length):
                assert (v >= lo - 1e-9).all() and (v <= hi + 1e-9).all()
            assert np.allclose(
                hi - lo, (element.vertices.max(axis=0) - element.vertices.min(axis=0)) + np.abs(d) * length
            )


def test_scene_add_rejects_overlap_but_not_touching() -> None:
    scene = Scene()
    b = shape_by_name(BRICK)
    scene.add(b, 1, np.eye(4))
    scene.add(b, 1, at(80, 0, 0))
    with pytest.raises(ValueError, match="collides with instance 1"):
        scene.add(b, 1, at(40, 0, 0))
    assert len(scene) == 2
    scene.add(b, 1, at(40, 0, 0), check_collision=False)  # explicitly unchecked
    assert len(scene) == 3


def turn_y(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_moves_that_turn_an_instance() -> None:
    b = shape_by_name(BRICK)
    world = world_with((BRICK, np.eye(4)))
    probe = at(0, 0, 50)  # x in [-40, 40], z in [30, 70]: clear of the unturned brick
    assert world.static_hit(b, probe) is None
    world.move(1, at(0, 0, 0, quarter=1))  # now z in [-40, 40]
    assert world.static_hit(b, probe) == 1
    world.move(1, at(0, 0, -20, quarter=1))  # a translation of the turned brick: z in [-60, 20]
    assert world.static_hit(b, probe) is None
    world.move(1, np.eye(4))
    assert world.static_hit(b, probe) is None
    assert world.static_hit(b, at(0, 0, 30)) == 1


def test_poses_that_are_not_axis_aligned() -> None:
    cube = shape_by_name("brick_1x1")
    diagonal = transform(turn_y(np.pi / 4))  # corners reach 9.5 * sqrt(2) = 13.4 along x
    neighbour = at(22, 0, 0)  # collision box from x = 12.5
    world = world_with(("brick_1x1", neighbour))
    assert world.static_hit(cube, np.eye(4)) is None
    assert world.static_hit(cube, diagonal) == 1
    # The same with the turned brick in the world, and after moving it between both kinds of pose.
    world = world_with(("brick_1x1", diagonal))
    assert world.static_hit(cube, neighbour) == 1
    world.move(1, np.eye(4))
    assert world.static_hit(cube, neighbour) is None
    world.move(1, diagonal)
    assert world.static_hit(cube, neighbour) == 1
    world.move(1, transform(turn_y(np.pi / 8)))  # corners reach 9.5 * (cos + sin)(pi / 8) = 12.4
    assert world.static_hit(cube, at(21.5, 0, 0)) == 1
    assert world.static_hit(cube, at(23, 0, 0)) is None


def test_float_dust_on_a_lattice_pose_changes_nothing() -> None:
    b = shape_by_name(BRICK)
    world = world_with((BRICK, np.eye(4)))
    dusty = at(60, 0, 0, quarter=1)
    dusty[:3, :3] += 1e-13
    assert world.static_hit(b, dusty) is None  # touching, as without the dust
    dusty[0, 3] -= 1.0
    assert world.static_hit(b, dusty) == 1
