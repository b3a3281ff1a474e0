from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import all_shapes, shape_by_name
from common.bricks.rotations import rot_y, transform
from common.bricks.shape import BrickShape, Polarity, SnapKind
from common.scene import edits
from common.scene.scene import Scene


def at(x: float, y: float, z: float, quarter: int = 0) -> np.ndarray:
    return transform(rot_y(quarter), np.array([x, y, z], dtype=np.float64))


def seated_pair() -> tuple[Scene, int]:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))
    return scene, scene.add(shape_by_name("brick_2x4"), 4, at(0, 24, 0))


@pytest.mark.parametrize("axis", [0, 2])
@pytest.mark.parametrize("distance", [8.0, -8.0])
def test_a_seated_brick_cannot_slide_8_ldu_sideways(axis: int, distance: float) -> None:
    scene, upper = seated_pair()
    before = scene[upper].pose.copy()
    anti = vertical_anti_studs(scene[upper].shape)[0]  # free to slide up: the move itself is what fails
    result = edits.translate(scene, upper, anti, axis, distance)
    assert not result.ok, result
    assert np.array_equal(scene[upper].pose, before)
    moved = before.copy()
    moved[axis, 3] += distance
    assert (
        scene.collision.static_hit(scene[upper].shape, moved, ignore=upper) == 1
    )  # the studs are in the way


def test_a_lifted_brick_can_still_slide_8_ldu() -> None:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))
    free = scene.add(shape_by_name("brick_2x4"), 4, at(0, 28, 0))  # above the studs
    assert edits.translate(scene, free, vertical_anti_studs(scene[free].shape)[0], 0, 8.0).ok


@pytest.mark.parametrize("offset", [(10, 0), (0, 10), (10, 10), (4, 0), (0, -2)])
def test_a_brick_off_the_grid_on_studs_collides(offset: tuple[int, int]) -> None:
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))
    brick = shape_by_name("brick_2x4")
    assert scene.collision.static_hit(brick, at(offset[0], 24, offset[1])) == 1
    assert (
        scene.collision.static_hit(brick, at(offset[0], 28, offset[1])) is None
    )  # resting on the studs' tops


@pytest.mark.parametrize("stud", [(0, 0), (-10, 0), (-20, 10), (10, 0)])
def test_a_stud_off_the_grid_under_the_middle_of_a_brick_hits_its_tubes(stud: tuple[int, int]) -> None:
    # A 1x1 plate under the middle of a 2x4 brick, far from its walls: only the tubes can refuse it.
    scene = Scene()
    scene.add(shape_by_name("plate_1x1"), 1, at(stud[0], 0, stud[1]))
    assert scene.collision.static_hit(shape_by_name("brick_2x4"), at(0, 24, 0)) == 1


@pytest.mark.parametrize("stud", [(-10, -10), (10, 10), (-30, 10)])
def test_a_stud_on_the_grid_under_a_brick_fits_between_tubes_and_walls(stud: tuple[int, int]) -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_1x1"), 1, at(stud[0], 0, stud[1]))
    assert scene.collision.static_hit(shape_by_name("brick_2x4"), at(0, 24, 0)) is None


def test_studs_meet_studs() -> None:
    # Two plates studs to studs (one upside down): the studs are solid now.
    scene = Scene()
    scene.add(shape_by_name("plate_2x2"), 1, np.eye(4))
    flipped = transform(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 6.0, 0.0]))
    assert scene.collision.static_hit(shape_by_name("plate_2x2"), flipped) == 1


def vertical_anti_studs(shape: BrickShape) -> list[int]:
    return [
        s.index
        for s in shape.snaps
        if s.kind == SnapKind.STUD and s.polarity == Polarity.ANTI_STUD and np.isclose(s.axis[1], 1.0)
    ]


def stud_snaps(shape: BrickShape) -> list[int]:
    return [s.index for s in shape.snaps if s.kind == SnapKind.STUD and s.polarity == Polarity.STUD]


@pytest.mark.parametrize("shape", [s for s in all_shapes() if vertical_anti_studs(s)], ids=lambda s: s.name)
def test_every_part_sits_on_studs_under_all_its_anti_studs(shape: BrickShape) -> None:
    # A 1x1 plate under each anti-stud: the part's hollow underside takes all their studs at once.
    scene = Scene()
    plate = shape_by_name("plate_1x1")
    part = scene.add(shape, 1, at(0, 100, 0), check_collision=False)
    for snap in vertical_anti_studs(shape):
        position = shape.snaps[snap].position + [0.0, 100.0, 0.0]
        scene.add(plate, 2, at(position[0], position[1], position[2]))
    assert scene.collision.static_hit(shape, scene[part].pose, ignore=part) is None
    assert len(scene.connections.edges_of(part)) >= len(vertical_anti_studs(shape))


@pytest.mark.parametrize("shape", [s for s in all_shapes() if stud_snaps(s)], ids=lambda s: s.name)
def test_every_stud_takes_a_1x1_plate(shape: BrickShape) -> None:
    # Sideways studs too (brackets, headlights): the plate's hollow fits over each stud in some roll.
    plate = shape_by_name("plate_1x1")
    anti = vertical_anti_studs(plate)[0]
    for snap in stud_snaps(shape):
        scene = Scene()
        scene.add(shape, 1, np.eye(4))
        poses = edits.mating_poses(plate, anti, shape.snaps[snap].frame, np.eye(4))
        assert any(scene.collision.static_hit(plate, pose) is None for pose in poses), (shape.name, snap)
