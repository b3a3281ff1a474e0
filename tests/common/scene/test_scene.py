from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_x, rot_y, transform
from common.scene.assembly import Assembly
from common.scene.scene import Scene, world_bounds


def at(x: float, y: float, z: float, quarter: int = 0) -> np.ndarray:
    return transform(rot_y(quarter), np.array([x, y, z], dtype=np.float64))


BRICK = shape_by_name("brick_2x4")
PLATE = shape_by_name("plate_2x2")


def three() -> Scene:
    scene = Scene()
    scene.add(BRICK, 1, np.eye(4))
    scene.add(BRICK, 4, at(0, 24, 0))
    scene.add(PLATE, 14, at(200, 8, 0))
    return scene


def test_ids_start_at_one_and_reuse_the_lowest_free() -> None:
    scene = three()
    assert [inst.id for inst in scene] == [1, 2, 3]
    assert scene.next_id() == 4
    scene.remove(2)
    assert scene.next_id() == 2
    assert scene.add(PLATE, 1, at(-200, 8, 0)) == 2
    assert scene.add(PLATE, 1, at(-300, 8, 0)) == 4


def test_container_protocol() -> None:
    scene = three()
    assert len(scene) == 3
    assert 1 in scene and 4 not in scene and "1" not in scene
    assert scene[3].shape is PLATE and scene[3].color == 14
    assert [i.id for i in scene.instances()] == [1, 2, 3]
    with pytest.raises(KeyError):
        scene[9]


def test_explicit_ids_keep_iteration_sorted() -> None:
    scene = Scene()
    scene.add(PLATE, 1, at(0, 8, 0), instance_id=7)
    scene.add(PLATE, 1, at(100, 8, 0), instance_id=3)
    assert [i.id for i in scene] == [3, 7]
    assert scene.next_id() == 1


@pytest.mark.parametrize("bad_id", [0, -3])
def test_add_rejects_invalid_ids(bad_id: int) -> None:
    scene = Scene()
    with pytest.raises(ValueError, match="invalid or already used"):
        scene.add(PLATE, 1, np.eye(4), instance_id=bad_id)
    assert len(scene) == 0 and scene.version == 0


def test_add_rejects_taken_id() -> None:
    scene = three()
    version = scene.version
    with pytest.raises(ValueError, match="instance id 2"):
        scene.add(PLATE, 1, at(500, 0, 0), instance_id=2)
    assert scene.version == version and len(scene) == 3


@pytest.mark.parametrize("pose", [np.eye(3), np.zeros(16), np.full((4, 4), np.nan), at(np.inf, 0, 0)])
def test_add_rejects_bad_poses(pose: np.ndarray) -> None:
    scene = Scene()
    with pytest.raises(ValueError, match="finite 4x4"):
        scene.add(PLATE, 1, pose)
    assert len(scene) == 0


def test_add_rejects_collisions_without_changes() -> None:
    scene = three()
    before, version = scene.assembly(), scene.version
    with pytest.raises(ValueError, match="collides with instance 1"):
        scene.add(BRICK, 1, at(20, 0, 0))
    assert scene.version == version
    assert scene.assembly().equals(before)
    assert scene.collision.static_hit(BRICK, at(20, 0, 0), ignore=1) is None  # nothing half-registered
    assert scene.next_id() == 4


def test_add_copies_the_pose() -> None:
    scene = Scene()
    pose = at(0, 8, 0)
    scene.add(PLATE, 1, pose)
    pose[0, 3] = 999.0
    assert scene[1].pose[0, 3] == 0.0


def test_version_counts_every_change() -> None:
    scene = Scene()
    assert scene.version == 0
    scene.add(PLATE, 1, np.eye(4))
    scene.add(PLATE, 1, at(0, 8, 0))
    assert scene.version == 2
    scene.move(2, at(0, 16, 0))
    assert scene.version == 3
    scene.recolor(2, 4)
    assert scene.version == 4 and scene[2].color == 4
    scene.remove(1)
    assert scene.version == 5
    scene.clear()
    assert scene.version == 6 and len(scene) == 0


def test_remove_updates_indexes_and_returns_the_instance() -> None:
    scene = three()
    assert scene.connections.neighbours(1) == {2}
    inst = scene.remove(2)
    assert inst.id == 2 and inst.shape is BRICK and inst.color == 4
    assert scene.edges() == []
    assert scene.collision.static_hit(BRICK, at(0, 24, 0)) is None
    with pytest.raises(KeyError):
        scene.remove(2)


def test_move_updates_bounds_collision_and_connections() -> None:
    scene = three()
    scene.move(3, at(0, 32, 0))  # the 2x2 plate on top of brick 2 (whose top face is at y = 24)
    inst = scene[3]
    assert np.array_equal(inst.bounds, [[-20, 24, -20], [20, 36, 20]])
    assert scene.collision.static_hit(PLATE, at(200, 8, 0)) is None
    assert scene.collision.static_hit(PLATE, at(0, 32, 0)) == 3
    assert scene.connections.neighbours(3) == {2}
    assert scene.connections.neighbours(2) == {1, 3}


def test_clear_empties_everything() -> None:
    scene = three()
    scene.clear()
    assert len(scene) == 0 and scene.edges() == [] and scene.bounds() is None
    assert scene.collision.static_hit(BRICK, np.eye(4)) is None
    assert scene.add(BRICK, 1, np.eye(4)) == 1


def test_world_bounds_of_turned_shapes() -> None:
    assert np.array_equal(world_bounds(BRICK, np.eye(4)), [[-40, -24, -20], [40, 4, 20]])
    assert np.array_equal(world_bounds(BRICK, at(100, 24, 0, quarter=1)), [[80, 0, -40], [120, 28, 40]])
    on_side = transform(rot_x(1))  # y -> z
    assert np.array_equal(world_bounds(BRICK, on_side), [[-40, -20, -24], [40, 20, 4]])


def test_world_bounds_are_the_extremes_of_the_turned_corners_for_any_rotation() -> None:
    rng = np.random.default_rng(0)
    lo, hi = BRICK.bbox
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    for _ in range(20):
        rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))  # not axis-aligned
        pose = transform(rotation, rng.normal(size=3) * 100)
        world = corners @ pose[:3, :3].T + pose[:3, 3]
        found = world_bounds(BRICK, pose)
        np.testing.assert_allclose(found, [world.min(axis=0), world.max(axis=0)], atol=1e-9)
        found[0, 0] += 1.0  # each call gives a new array: the cached turned box is not touched
        np.testing.assert_allclose(world_bounds(BRICK, pose)[0, 0], world.min(axis=0)[0], atol=1e-9)


def test_scene_bounds_with_exclusion() -> None:
    scene = three()
    assert np.array_equal(scene.bounds(), [[-40, -24, -20], [220, 28, 20]])
    assert np.array_equal(scene.bounds(exclude=3), [[-40, -24, -20], [40, 28, 20]])
    assert Scene().bounds() is None
    single = Scene()
    single.add(PLATE, 1, np.eye(4))
    assert single.bounds(exclude=1) is None


def test_components() -> None:
    scene = three()
    assert scene.components() == [{1, 2}, {3}]
    scene.move(3, at(0, 32, 0))
    assert scene.components() == [{1, 2, 3}]
    assert Scene().components() == []


def test_copy_is_independent() -> None:
    scene = three()
    scene.remove(1)  # a gap in the ids must survive the copy
    copy = scene.copy()
    assert [i.id for i in copy] == [2, 3]
    assert copy.assembly().equals(scene.assembly())
    assert copy.edges() == scene.edges()
    copy.move(3, at(300, 8, 0))
    copy.recolor(2, 0)
    assert np.array_equal(scene[3].pose, at(200, 8, 0))
    assert scene[2].color == 4
    assert scene.collision.static_hit(PLATE, at(300, 8, 0)) is None
    assert copy.collision.static_hit(PLATE, at(300, 8, 0)) == 3


def test_assembly_round_trip_recomputes_edges() -> None:
    scene = three()
    scene.move(3, at(0, 32, 0))
    record = scene.assembly()
    rebuilt = Scene.from_assembly(record)
    assert rebuilt.assembly().equals(record)
    assert rebuilt.edges() == scene.edges()
    # Edges are geometry, not data: a record with its edges dropped rebuilds them.
    stripped = Assembly(record.shape, record.color, record.pose, np.zeros((4, 0), np.int64))
    assert Scene.from_assembly(stripped).edges() == scene.edges()


def test_from_assembly_honours_check_axes() -> None:
    record = three().assembly()
    assert Scene.from_assembly(record, check_axes=False).connections.check_axes is False
    assert Scene.from_assembly(record).connections.check_axes is True
