from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rot_x, rot_y, transform
from common.bricks.shape import Polarity
from common.data.rc import RCConfig, sample_rc_scene
from common.scene import edits
from common.scene.connections import CONNECT_DISTANCE, ConnectionIndex
from common.scene.scene import Scene


def at(x: float, y: float, z: float, quarter: int = 0) -> np.ndarray:
    return transform(rot_y(quarter), np.array([x, y, z], dtype=np.float64))


def check_edge_geometry(scene: Scene) -> None:
    """Every edge joins a stud and an anti-stud at the same world point, and is listed both ways."""
    edges = scene.edges()
    assert len(set(edges)) == len(edges)
    as_set = set(edges)
    for a, b, sa, sb in edges:
        assert (b, a, sb, sa) in as_set
        pa = scene[a].pose @ scene[a].shape.snaps[sa].frame
        pb = scene[b].pose @ scene[b].shape.snaps[sb].frame
        assert np.linalg.norm(pa[:3, 3] - pb[:3, 3]) <= CONNECT_DISTANCE
        assert scene[a].shape.snaps[sa].polarity == -scene[b].shape.snaps[sb].polarity


def test_stacked_bricks_one_edge_per_stud_both_directions() -> None:
    scene = Scene()
    b = shape_by_name("brick_2x4")
    lower = scene.add(b, 1, np.eye(4))
    upper = scene.add(b, 4, at(0, 24, 0))
    edges = scene.edges()
    assert len(edges) == 16
    forward = [e for e in edges if e[0] == lower]
    assert len(forward) == 8
    assert {e[2] for e in forward} == set(range(8))  # every stud of the lower brick
    assert {e[3] for e in forward} == set(range(8, 16))  # every anti-stud of the upper brick
    for _, _, sa, sb in forward:
        assert np.array_equal(b.snap_positions[sa][[0, 2]], b.snap_positions[sb][[0, 2]])
    assert scene.connections.neighbours(lower) == {upper}
    assert scene.connections.neighbours(upper) == {lower}
    check_edge_geometry(scene)


@pytest.mark.parametrize(
    "offset, overlapping",
    [((20, 0), 6), ((40, 0), 4), ((60, 0), 2), ((80, 0), 0), ((0, 20), 4), ((20, 20), 3), ((-60, -20), 1)],
)
def test_offset_stacks_connect_the_overlapping_studs(offset: tuple[int, int], overlapping: int) -> None:
    scene = Scene()
    b = shape_by_name("brick_2x4")
    scene.add(b, 1, np.eye(4))
    scene.add(b, 4, at(offset[0], 24, offset[1]))
    assert len(scene.edges()) == 2 * overlapping
    check_edge_geometry(scene)


def test_crossed_bricks_connect_the_overlap() -> None:
    scene = Scene()
    b = shape_by_name("brick_2x4")
    scene.add(b, 1, np.eye(4))
    scene.add(b, 4, at(0, 24, 0, quarter=1))
    assert len(scene.edges()) == 2 * 4
    check_edge_geometry(scene)


def test_plates_and_bricks_mix_heights() -> None:
    scene = Scene()
    plate, brick = shape_by_name("plate_2x4"), shape_by_name("brick_2x4")
    scene.add(plate, 1, np.eye(4))
    scene.add(brick, 2, at(0, 24, 0))  # a gap: brick bottom at y=0 equals the plate's top: connected
    assert len(scene.edges()) == 16
    scene = Scene()
    scene.add(plate, 1, np.eye(4))
    scene.add(plate, 2, at(0, 16, 0))  # 8 LDU gap above the plate: no edge
    assert scene.edges() == []


def test_side_by_side_bricks_are_not_connected() -> None:
    scene = Scene()
    b = shape_by_name("brick_2x4")
    scene.add(b, 1, np.eye(4))
    scene.add(b, 1, at(80, 0, 0))
    assert scene.edges() == []
    assert len(scene.components()) == 2


def test_distance_tolerance() -> None:
    b = shape_by_name("plate_1x1")
    # Off the lattice the studs collide; this checks the connection rule alone.
    scene = Scene()
    scene.add(b, 1, np.eye(4))
    scene.add(b, 1, at(CONNECT_DISTANCE, 8, 0), check_collision=False)
    assert len(scene.edges()) == 2
    scene = Scene()
    scene.add(b, 1, np.eye(4))
    scene.add(b, 1, at(CONNECT_DISTANCE + 0.5, 8, 0), check_collision=False)
    assert scene.edges() == []


def test_same_polarity_never_connects() -> None:
    # A plate flipped upside down with its studs on the other plate's studs.
    p = shape_by_name("plate_1x1")
    for check_axes in (True, False):
        index = ConnectionIndex(check_axes=check_axes)
        index.add(1, p, np.eye(4))
        index.add(2, p, transform(rot_x(2)))  # studs at the origin pointing down
        assert index.edges() == []


def bracket_with_side_plate() -> tuple[Scene, int, int]:
    scene = Scene()
    bracket = shape_by_name("bracket_1x2_1x4")
    plate = shape_by_name("plate_1x4")
    b = scene.add(bracket, 1, np.eye(4))
    side_stud = next(s.index for s in bracket.snaps if s.axis[2] == -1)  # x = -30
    anti = next(s.index for s in plate.snaps if s.polarity == Polarity.ANTI_STUD)  # x = -30
    poses = edits.mating_poses(plate, anti, bracket.snaps[side_stud].frame, np.eye(4))
    p = scene.add(plate, 4, poses[0])
    return scene, b, p


def test_side_attachment_on_bracket_studs() -> None:
    scene, b, p = bracket_with_side_plate()
    bracket = scene[b].shape
    side = {s.index for s in bracket.snaps if s.axis[2] == -1}
    forward = [e for e in scene.edges() if e[0] == b]
    assert len(forward) == 4
    assert {e[2] for e in forward} == side
    assert len(scene.edges()) == 8
    # The plate's insertion axis is horizontal: its studs face -z.
    _, axes = scene.connections.world_snaps(p)
    assert np.allclose(axes, [0.0, 0.0, -1.0])
    check_edge_geometry(scene)


def test_side_attachment_via_pick_and_place() -> None:
    scene = Scene()
    bracket = shape_by_name("bracket_1x2_1x4")
    plate = shape_by_name("plate_1x4")
    b = scene.add(bracket, 1, np.eye(4))
    p = scene.add(plate, 4, at(0, 100, 200))
    assert scene.edges() == []
    anti = plate.snaps[5].index
    assert plate.snaps[anti].polarity == Polarity.ANTI_STUD
    result = edits.pick_and_place(scene, (p, anti), (b, 3))
    assert result.ok, result.reason
    forward = [e for e in scene.edges() if e[0] == b]
    assert len(forward) == 4
    assert (b, p, 3, anti) in scene.edges()
    assert all(bracket.snaps[e[2]].axis[2] == -1 for e in forward)
    check_edge_geometry(scene)


def misaligned_pair() -> tuple[np.ndarray, np.ndarray]:
    """A 1x1 plate whose anti-stud sits exactly on another plate's stud, with a perpendicular axis."""
    r = rot_x(1)  # local +Y -> world +Z
    anti_local = np.array([0.0, -8.0, 0.0])
    pose = transform(r, -(r @ anti_local))  # the anti-stud lands on the origin
    return np.eye(4), pose


def test_misaligned_axes_do_not_connect_when_checked() -> None:
    p = shape_by_name("plate_1x1")
    a, b = misaligned_pair()
    index = ConnectionIndex(check_axes=True)
    index.add(1, p, a)
    index.add(2, p, b)
    positions, axes = index.world_snaps(2)
    assert np.allclose(positions[1], 0.0) and np.allclose(axes[1], [0, 0, 1])
    assert index.edges() == []
    assert not index.is_connected(1, 0)


def test_unchecked_axes_connect_by_distance_only() -> None:
    p = shape_by_name("plate_1x1")
    a, b = misaligned_pair()
    index = ConnectionIndex(check_axes=False)
    index.add(1, p, a)
    index.add(2, p, b)
    assert index.edges() == [(1, 2, 0, 1), (2, 1, 1, 0)]
    scene = Scene(check_axes=False)
    scene.add(p, 1, a)
    scene.add(p, 1, b, check_collision=False)
    assert scene.edges() == [(1, 2, 0, 1), (2, 1, 1, 0)]
    assert scene.copy().connections.check_axes is False


def test_reversed_axes_do_not_connect_when_checked() -> None:
    p = shape_by_name("plate_1x1")
    # The plate hangs upside down below: its anti-stud sits on the stud, its stud on the anti-stud,
    # both with reversed axes. Distance alone pairs both.
    r = rot_x(2)
    pose = transform(r, -(r @ np.array([0.0, -8.0, 0.0])))
    for check_axes, expected in ((True, 0), (False, 4)):
        index = ConnectionIndex(check_axes=check_axes)
        index.add(1, p, np.eye(4))
        index.add(2, p, pose)
        assert len(index.edges()) == expected


def test_index_api_and_removal() -> None:
    b = shape_by_name("brick_2x2")
    index = ConnectionIndex()
    index.add(1, b, np.eye(4))
    index.add(2, b, at(0, 24, 0))
    index.add(3, b, at(0, 48, 0))
    assert index.neighbours(2) == {1, 3}
    assert index.edges_of(1) == {s: (2, s + 4) for s in range(4)}
    assert index.is_connected(2, 0) and index.is_connected(2, 4)
    edges = index.edges_of(1)
    edges.clear()  # a copy: the index is unaffected
    assert index.is_connected(1, 0)
    index.remove(2)
    assert index.edges() == []
    assert index.neighbours(1) == set() and index.neighbours(3) == set()
    with pytest.raises(KeyError):
        index.neighbours(2)
    index.move(3, b, at(0, 24, 0))
    assert len(index.edges()) == 8
    index.clear()
    assert index.edges() == []
    index.add(1, b, np.eye(4))
    assert index.edges() == []


def test_move_away_and_back_restores_edges() -> None:
    scene = Scene()
    b = shape_by_name("brick_2x4")
    scene.add(b, 1, np.eye(4))
    scene.add(b, 2, at(0, 24, 0))
    before = scene.edges()
    scene.move(2, at(0, 200, 0))
    assert scene.edges() == []
    scene.move(2, at(0, 24, 0))
    assert scene.edges() == before


def random_edit(scene: Scene, rng: np.random.Generator, shapes: list[str]) -> edits.EditResult:
    ids = [inst.id for inst in scene]
    kind = rng.choice(["translate", "place", "rotate", "remove", "insert"], p=[0.3, 0.35, 0.15, 0.1, 0.1])
    if kind == "insert" or not ids:
        return edits.insert(scene, shape_by_name(str(rng.choice(shapes))), 1)
    iid = int(rng.choice(ids))
    snap = int(rng.integers(len(scene[iid].shape.snaps)))
    if kind == "translate":
        distance = float(rng.choice(edits.TRANSLATE_DISTANCES)) * float(rng.choice([-1, 1]))
        return edits.translate(scene, iid, snap, int(rng.integers(3)), distance)
    if kind == "rotate":
        return edits.rotate(scene, iid, snap, ORTHOGONAL_ROTATIONS[int(rng.integers(24))])
    if kind == "remove":
        return edits.remove(scene, iid, snap)
    others = [i for i in ids if i != iid]
    if not others:
        return edits.pick_and_place(scene, (iid, snap), None)
    target = int(rng.choice(others))
    pol = scene[iid].shape.snaps[snap].polarity
    candidates = [s.index for s in scene[target].shape.snaps if s.polarity != pol]
    return edits.pick_and_place(scene, (iid, snap), (target, int(rng.choice(candidates))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_incremental_updates_equal_rebuild(seed: int) -> None:
    rng = np.random.default_rng(seed)
    scene = sample_rc_scene(RCConfig(bricks=8), rng)
    shapes = ["brick_2x4", "plate_2x2", "plate_1x4", "bracket_1x2_1x4", "wing_2x3_right", "plate_3x3_cut"]
    successes = 0
    for step in range(150):
        before = scene.version
        result = random_edit(scene, rng, shapes)
        if not result.ok:
            assert scene.version == before
            continue
        successes += 1
        rebuilt = scene.copy()
        assert scene.edges() == rebuilt.edges(), f"step {step}: {result}"
        assert scene.assembly().equals(rebuilt.assembly())
        for inst in scene:
            assert scene.collision.static_hit(inst.shape, inst.pose, ignore=inst.id) is None
    assert successes >= 40  # the edits really exercised the index
    check_edge_geometry(scene)


def test_incremental_updates_equal_rebuild_with_raw_moves() -> None:
    # Scene.move bypasses the motion rule; moves on the lattice still must match a rebuild.
    rng = np.random.default_rng(5)
    scene = Scene()
    b = shape_by_name("plate_1x2")
    for i in range(12):  # crossed 1x2 plates are half a stud off each other's lattice: no collision checks
        scene.add(b, 1, at(0, 8 * i, 0, quarter=i % 2), check_collision=False)
    connected_seen = 0
    for _ in range(300):
        iid = int(rng.integers(1, 13))
        # Stay in a column of 1x2 plates one plate apart so that no two bricks ever overlap.
        pose = at(
            20 * int(rng.integers(-1, 2)), 8 * (iid - 1), 20 * int(rng.integers(-1, 2)), int(rng.integers(4))
        )
        scene.move(iid, pose)
        assert scene.edges() == scene.copy().edges()
        connected_seen += bool(scene.edges())
    assert connected_seen > 100


def test_benchmark_vehicle_is_a_valid_connected_body() -> None:
    from bench.scenes import VEHICLE_BRICKS, vehicle_scene

    scene = vehicle_scene()
    assert len(scene) == VEHICLE_BRICKS == 73
    assert len(scene.components()) == 1
    for inst in scene:
        assert scene.collision.static_hit(inst.shape, inst.pose, ignore=inst.id) is None
    check_edge_geometry(scene)
    # Side connections: the brackets' horizontal studs carry the grille and the tail panel.
    side = [
        (a, sa)
        for a, _, sa, _ in scene.edges()
        if scene[a].shape.name == "bracket_1x2_1x4" and abs(scene[a].shape.snaps[sa].axis[1]) < 1e-9
    ]
    assert len(side) == 8
    assert scene.edges() == scene.copy().edges()
    assert vehicle_scene().assembly().equals(scene.assembly())  # deterministic


def test_incremental_updates_equal_rebuild_on_the_vehicle() -> None:
    from bench.scenes import vehicle_scene

    rng = np.random.default_rng(11)
    scene = vehicle_scene()
    successes = 0
    for _ in range(160):  # studs refuse off-lattice moves, so fewer random edits succeed
        result = random_edit(scene, rng, ["plate_2x4", "brick_1x2", "wing_2x4_left"])
        if result.ok:
            successes += 1
            assert scene.edges() == scene.copy().edges()
    assert successes >= 20
