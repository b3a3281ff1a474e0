from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_y, transform
from common.scene.assembly import Assembly
from common.scene.scene import Scene


def at(x: float, y: float, z: float, quarter: int = 0) -> np.ndarray:
    return transform(rot_y(quarter), np.array([x, y, z], dtype=np.float64))


def scene_with_gap() -> Scene:
    """Ids 1, 3 and 4 (2 removed): brick 3 on brick 1, plate 4 alone."""
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 1, np.eye(4))
    scene.add(shape_by_name("plate_1x1"), 7, at(500, 8, 0))
    scene.add(shape_by_name("brick_2x2"), 4, at(20, 24, 0, quarter=1))
    scene.add(shape_by_name("wing_2x3_right"), 14, at(-300, 8, 0))
    scene.remove(2)
    return scene


def test_empty_record() -> None:
    empty = Assembly.empty()
    assert empty.shape.shape == (1,) and empty.color.shape == (1,)
    assert empty.pose.shape == (1, 4, 4) and empty.edges.shape == (4, 0)
    assert len(empty) == 0 and list(empty.instance_ids) == []
    room = Assembly.empty(5)
    assert room.shape.shape == (6,)
    assert np.array_equal(room.pose, np.tile(np.eye(4), (6, 1, 1)))
    assert room.shape.dtype == np.int64 and room.edges.dtype == np.int64
    assert Scene().assembly().equals(Assembly.empty())


def test_record_shapes_and_contents() -> None:
    scene = scene_with_gap()
    record = scene.assembly()
    assert record.shape.shape == (5,)  # N + 1 with N the largest id
    assert record.pose.shape == (5, 4, 4) and record.pose.dtype == np.float64
    assert list(record.shape) == [0, 20, 0, 18, 25]  # class ids; 0 = no instance
    assert list(record.color) == [0, 1, 0, 4, 14]
    assert list(record.instance_ids) == [1, 3, 4] and len(record) == 3
    assert np.array_equal(record.pose[0], np.eye(4)) and np.array_equal(record.pose[2], np.eye(4))
    assert np.array_equal(record.pose[3], at(20, 24, 0, quarter=1))
    assert record.edges.shape == (4, 8)  # 4 studs of the 2x2 on the 2x4, both directions
    a, b, sa, sb = record.edges
    assert set(zip(a.tolist(), b.tolist(), strict=True)) == {(1, 3), (3, 1)}
    assert int(np.count_nonzero(a == 1)) == 4
    edges = {tuple(e) for e in record.edges.T.tolist()}
    assert all((b, a, sb, sa) in edges for a, b, sa, sb in edges)
    assert sa.max() < 16 and sb.max() < 8


def test_padded_sizes_and_contents() -> None:
    record = scene_with_gap().assembly()
    padded = record.padded(max_instances=32, max_edges=512)
    assert padded.shape.shape == (33,) and padded.color.shape == (33,)
    assert padded.pose.shape == (33, 4, 4) and padded.edges.shape == (4, 512)
    assert np.array_equal(padded.shape[:5], record.shape) and not padded.shape[5:].any()
    assert np.array_equal(padded.color[:5], record.color)
    assert np.array_equal(padded.pose[:5], record.pose)
    assert np.array_equal(padded.pose[5:], np.tile(np.eye(4), (28, 1, 1)))
    assert np.array_equal(padded.edges[:, :8], record.edges) and not padded.edges[:, 8:].any()
    assert padded.equals(record) and record.equals(padded)
    assert len(padded) == 3
    # The original is untouched.
    assert record.edges.shape == (4, 8)


def test_padded_exact_fit() -> None:
    record = scene_with_gap().assembly()
    tight = record.padded(max_instances=4, max_edges=8)
    assert tight.shape.shape == (5,) and tight.edges.shape == (4, 8)
    assert tight.equals(record)


def test_padded_can_shrink_trailing_empty_rows() -> None:
    scene = scene_with_gap()
    record = replace(
        scene.assembly(),
        shape=np.append(scene.assembly().shape, [0, 0]),
        color=np.append(scene.assembly().color, [0, 0]),
    )
    shrunk = record.padded(max_instances=4, max_edges=8)
    assert shrunk.shape.shape == (5,)
    assert shrunk.equals(scene.assembly())


def test_padded_errors() -> None:
    record = scene_with_gap().assembly()
    with pytest.raises(ValueError, match="instance id 4 exceeds max_instances=3"):
        record.padded(max_instances=3, max_edges=100)
    with pytest.raises(ValueError, match="8 edges exceed max_edges=7"):
        record.padded(max_instances=10, max_edges=7)


def test_equals_detects_every_difference() -> None:
    scene = scene_with_gap()
    record = scene.assembly()
    assert record.equals(scene.copy().assembly())

    other = scene.copy()
    other.recolor(4, 1)
    assert not record.equals(other.assembly())

    other = scene.copy()
    other.move(4, at(-300, 8.5, 0))
    assert not record.equals(other.assembly())

    other = scene.copy()
    other.move(4, at(-300, 8, 0, quarter=2))
    assert not record.equals(other.assembly())

    other = scene.copy()
    other.remove(4)
    assert not record.equals(other.assembly()) and not other.assembly().equals(record)

    # Same bricks under other ids.
    moved = Scene()
    for inst in scene:
        moved.add(inst.shape, inst.color, inst.pose, instance_id=inst.id + 1)
    assert not record.equals(moved.assembly())

    # A different shape at the same pose.
    swapped = replace(record, shape=np.where(record.shape == 25, 24, record.shape))
    assert not record.equals(swapped)

    # Same bricks, edges differ.
    no_edges = replace(record, edges=np.zeros((4, 0), np.int64))
    assert not record.equals(no_edges)
    one_way = replace(record, edges=record.edges[:, record.edges[0] == 1])
    assert not record.equals(one_way)


def test_equals_ignores_edge_order_and_padding() -> None:
    record = scene_with_gap().assembly()
    shuffled = replace(record, edges=record.edges[:, ::-1].copy())
    assert record.equals(shuffled)
    assert record.padded(16, 64).equals(shuffled.padded(8, 100))
