from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from common.bricks.catalog import all_shapes, catalog, shape_by_id, shape_by_ldraw, shape_by_name
from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rot_y
from common.bricks.shape import COLLISION_MARGIN, PLATE_HEIGHT, STUD_HEIGHT, BrickShape, Polarity, SnapKind
from common.bricks.vehicle_parts import (
    AXLE_PIN_X,
    HEADLIGHT_STUD_Y,
    HINGE,
    ROTOR_PIN,
    STUD,
    TIRE,
    VEHICLE_FACTORIES,
    WHEEL_PIN,
)
from common.scene.edits import mating_poses, remove
from common.scene.ldraw import scene_from_text, scene_to_text
from common.scene.scene import Scene

# The stable identity of the vehicle parts: class id, catalog name, LDraw part. Never renumber.
EXPECTED = [
    (28, "plate_1x10", "4477"),
    (29, "plate_1x12", "60479"),
    (30, "plate_2x10", "3832"),
    (31, "plate_2x12", "2445"),
    (32, "plate_2x16", "4282"),
    (33, "plate_4x8", "3035"),
    (34, "plate_4x12", "3029"),
    (35, "brick_1x10", "6111"),
    (36, "brick_1x12", "6112"),
    (37, "brick_2x8", "3007"),
    (38, "brick_2x10", "3006"),
    (39, "axle_plate_2x2", "4600"),
    (40, "wheel_small", "4624"),
    (41, "wheel_large", "6014"),
    (42, "tire_small", "3641"),
    (43, "tire_medium", "4084"),
    (44, "tire_large", "6015"),
    (45, "fender_2x4", "3788"),
    (46, "windscreen_2x4x2", "3823"),
    (47, "windscreen_3x4", "2437"),
    (48, "windscreen_3x4_curved", "4866"),
    (49, "windscreen_2x4x2_vertical", "4594"),
    (50, "panel_1x4x3", "4215"),
    (51, "canopy_4x4", "2483"),
    (52, "hinge_plate_1x4", "4315"),
    (53, "panel_1x2x2", "4864"),
    (54, "wing_3x8_right", "50304"),
    (55, "wing_3x8_left", "50305"),
    (56, "plate_1x2_jet", "3475"),
    (57, "wing_3x4_cutout", "4859"),
    (58, "tail_4x1x3", "3479"),
    (59, "tile_2x2_pin", "2460"),
    (60, "propeller_4_blade", "2479"),
    (61, "brick_1x1_headlight", "4070"),
    (62, "cone_1x1", "4589"),
    (63, "brick_1x1_round", "3062"),
    (64, "plate_1x1_round", "6141"),
    (65, "tile_1x1", "3070"),
    (66, "tile_1x1_round", "98138"),
    (67, "plate_1x2_jumper", "3794"),
    (68, "antenna_1x4", "3957"),
]
NAMES = [name for _, name, _ in EXPECTED]
FILL = [n for n in NAMES[:11]]


def _rounded(points: np.ndarray) -> set[tuple[float, ...]]:
    return set(map(tuple, np.round(points, 3).tolist()))


def _mesh_and_snap_symmetries(shape: BrickShape) -> tuple[int, ...]:
    verts = np.asarray(shape.mesh.vertices)

    def snaps(r: np.ndarray) -> set[tuple[float, ...]]:
        rows = np.column_stack([shape.snap_positions @ r.T, shape.snap_axes @ r.T, shape.snap_polarities])
        return _rounded(rows)

    base_v, base_s = _rounded(verts), snaps(np.eye(3))
    return tuple(
        i
        for i, r in enumerate(ORTHOGONAL_ROTATIONS)
        if _rounded(verts @ r.T) == base_v and snaps(r) == base_s
    )


def _world(scene: Scene, iid: int, snap: int) -> np.ndarray:
    inst = scene[iid]
    return inst.pose @ inst.shape.snaps[snap].frame


def _index(shape: BrickShape, kind: str, polarity: Polarity) -> int:
    return next(s.index for s in shape.snaps if s.kind == kind and s.polarity == polarity)


def _mate(scene: Scene, shape: BrickShape, snap: int, frame: np.ndarray) -> int:
    for pose in mating_poses(shape, snap, frame, np.eye(4)):
        if scene.collision.static_hit(shape, pose) is None:
            return scene.add(shape, 1, pose)
    raise AssertionError(f"{shape.name} collides in every roll")


def _free_along(scene: Scene, iid: int, snap: int) -> bool:
    inst = scene[iid]
    return scene.collision.slide_hit(inst.shape, inst.pose, snap, ignore=iid) is None


# ------------------------------------------------------------------------- identity


def test_identity_table() -> None:
    assert len(VEHICLE_FACTORIES) == len(EXPECTED)
    got = [(s.class_id, s.name, s.ldraw_part) for s in all_shapes() if s.class_id >= 28]
    assert got == EXPECTED


def test_ids_continue_the_catalog_densely() -> None:
    ids = [s.class_id for s in all_shapes()]
    assert ids == list(range(1, len(ids) + 1))
    assert catalog().max_class_id == 68
    assert len({s.ldraw_part for s in all_shapes()}) == len(ids)


@pytest.mark.parametrize("class_id, name, part", EXPECTED)
def test_lookups(class_id: int, name: str, part: str) -> None:
    shape = shape_by_name(name)
    assert shape_by_id(class_id) is shape
    assert shape_by_ldraw(part + ".dat") is shape


# ------------------------------------------------------------------------- snaps


@pytest.mark.parametrize("name", NAMES)
def test_snap_frames(name: str) -> None:
    shape = shape_by_name(name)
    assert shape.snaps
    for i, snap in enumerate(shape.snaps):
        assert snap.index == i
        assert isinstance(snap.kind, SnapKind)
        r = snap.frame[:3, :3]
        assert np.allclose(r @ r.T, np.eye(3)) and np.isclose(np.linalg.det(r), 1.0)
        assert np.array_equal(snap.frame[3], [0, 0, 0, 1])
        assert np.count_nonzero(np.round(snap.axis, 9)) == 1 and np.isclose(np.linalg.norm(snap.axis), 1.0)
    # Male snaps first, studs before other kinds within a polarity.
    keys = [(-int(s.polarity), s.kind != STUD) for s in shape.snaps]
    assert keys == sorted(keys)


@pytest.mark.parametrize("name", NAMES)
def test_vertical_studs_on_the_lattice(name: str) -> None:
    shape = shape_by_name(name)
    for snap in shape.snaps:
        if snap.kind != STUD or abs(snap.axis[1]) < 0.999:
            continue
        x, y, z = snap.position.tolist()
        assert x % 10 == 0 and z % 10 == 0 and y % 4 == 0, (name, snap.index, snap.position)


@pytest.mark.parametrize("name", FILL)
def test_fill_parts_are_plain_rectangles(name: str) -> None:
    shape = shape_by_name(name)
    small, large = (int(v) for v in name.split("_")[1].split("x"))
    height = PLATE_HEIGHT * (1 if name.startswith("plate") else 3)
    nx, nz = round(float(np.ptp(shape.bbox[:, 0])) / 20), round(float(np.ptp(shape.bbox[:, 2])) / 20)
    assert sorted((nx, nz)) == [small, large]
    assert len(shape.snaps) == 2 * small * large
    assert shape.bbox[0, 1] == -height and shape.bbox[1, 1] == STUD_HEIGHT
    studs = {tuple(s.position[[0, 2]]) for s in shape.snaps if s.polarity == Polarity.STUD}
    holes = {tuple(s.position[[0, 2]]) for s in shape.snaps if s.polarity == Polarity.ANTI_STUD}
    assert studs == holes and len(studs) == small * large


@pytest.mark.parametrize("name", NAMES)
def test_collision_inside_the_mesh_box(name: str) -> None:
    shape = shape_by_name(name)
    for element in shape.collision:
        assert (element.vertices >= shape.bbox[0] + COLLISION_MARGIN - 1e-6).all(), name
        assert (element.vertices <= shape.bbox[1] - COLLISION_MARGIN + 1e-6).all(), name


@pytest.mark.parametrize("name", NAMES)
def test_symmetry_matches_mesh_and_snaps(name: str) -> None:
    shape = shape_by_name(name)
    assert shape.symmetry[0] == 0
    assert shape.symmetry == _mesh_and_snap_symmetries(shape)


def test_expected_symmetries() -> None:
    assert len(shape_by_name("plate_1x1_round").symmetry) == 4
    assert len(shape_by_name("wheel_small").symmetry) == 4  # quarter turns about its axle (Z)
    assert shape_by_name("wing_3x8_right").symmetry == (0,)
    assert shape_by_name("brick_1x1_headlight").symmetry == (0,)
    assert len(shape_by_name("plate_2x16").symmetry) == 2


def test_new_kinds_pair_up() -> None:
    for kind, male, female in [
        (WHEEL_PIN, "axle_plate_2x2", "wheel_small"),
        (TIRE, "wheel_small", "tire_small"),
        (HINGE, "hinge_plate_1x4", "canopy_4x4"),
        (ROTOR_PIN, "tile_2x2_pin", "propeller_4_blade"),
    ]:
        assert any(s.kind == kind and s.polarity == Polarity.STUD for s in shape_by_name(male).snaps)
        assert any(s.kind == kind and s.polarity == Polarity.ANTI_STUD for s in shape_by_name(female).snaps)


def test_unsupported_features_carry_no_snap() -> None:
    assert all(
        s.axis[1] > 0.999 and s.polarity == Polarity.ANTI_STUD for s in shape_by_name("antenna_1x4").snaps
    )
    assert not any(s.polarity == Polarity.STUD for s in shape_by_name("tile_1x1").snaps)
    assert not any(s.polarity == Polarity.STUD for s in shape_by_name("tile_1x1_round").snaps)
    assert [s.kind for s in shape_by_name("canopy_4x4").snaps] == [HINGE]
    jumper = shape_by_name("plate_1x2_jumper")
    assert [tuple(s.position) for s in jumper.snaps if s.polarity == Polarity.STUD] == [(0.0, 0.0, 0.0)]


def test_only_stud_kind_snaps_get_stud_meshes() -> None:
    # The wheel's rim (tire +) snap sits at the centre of its axle: it must not grow a stud cylinder.
    wheel = shape_by_name("wheel_small")
    assert np.allclose(wheel.bbox, [[-10, -10, -8], [10, 10, 8]])


# ------------------------------------------------------------------------- mating


def test_wheel_and_tyre_mount_sideways_and_come_off_outwards() -> None:
    scene = Scene()
    axle = scene.add(shape_by_name("axle_plate_2x2"), 1, np.eye(4))
    wheel, tire = shape_by_name("wheel_small"), shape_by_name("tire_medium")
    pins = [s.index for s in scene[axle].shape.snaps if s.kind == WHEEL_PIN]
    assert len(pins) == 2
    for pin in pins:
        w = _mate(scene, wheel, _index(wheel, WHEEL_PIN, Polarity.ANTI_STUD), _world(scene, axle, pin))
        axis = _world(scene, axle, pin)[:3, 1]
        assert abs(axis[0]) == 1.0  # sideways
        assert scene[w].pose[0, 3] * axis[0] > AXLE_PIN_X  # the wheel is outside the plate
        t = _mate(
            scene,
            tire,
            _index(tire, TIRE, Polarity.ANTI_STUD),
            _world(scene, w, _index(wheel, TIRE, Polarity.STUD)),
        )
        assert np.allclose(scene[t].pose[:3, 3], scene[w].pose[:3, 3])  # concentric
        assert scene.connections.neighbours(t) == {w}
        assert axle in scene.connections.neighbours(w)
        assert _free_along(scene, t, 0)  # the tyre slides off outwards
        # The motion rule is geometric only: the wheel could also leave through the tyre's open bore.
        assert _free_along(scene, w, _index(wheel, WHEEL_PIN, Polarity.ANTI_STUD))
    for inst in scene.instances():
        assert scene.collision.static_hit(inst.shape, inst.pose, ignore=inst.id) is None
    assert len(scene.components()) == 1


def test_canopy_hangs_from_the_hinge_and_slides_forwards() -> None:
    scene = Scene()
    # A base only under the hinge plate: the canopy hangs down in front of it, over nothing.
    base = scene.add(
        shape_by_name("plate_1x4"), 1, np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 30], [0, 0, 0, 1.0]])
    )
    hinge = scene.add(
        shape_by_name("hinge_plate_1x4"),
        1,
        np.array([[1, 0, 0, 0], [0, 1, 0, 8], [0, 0, 1, 30], [0, 0, 0, 1.0]]),
    )
    canopy = shape_by_name("canopy_4x4")
    finger = _index(scene[hinge].shape, HINGE, Polarity.STUD)
    c = _mate(scene, canopy, 0, _world(scene, hinge, finger))
    assert scene.connections.neighbours(c) == {hinge}
    assert _free_along(scene, c, 0)
    assert base in scene.connections.neighbours(hinge)


def test_propeller_on_the_pin_tile_takes_blade_plates() -> None:
    scene = Scene()
    tile = scene.add(shape_by_name("tile_2x2_pin"), 1, np.eye(4))
    prop = shape_by_name("propeller_4_blade")
    p = _mate(
        scene,
        prop,
        _index(prop, ROTOR_PIN, Polarity.ANTI_STUD),
        _world(scene, tile, _index(scene[tile].shape, ROTOR_PIN, Polarity.STUD)),
    )
    hub = scene[p].pose[:3, 3]
    blade = scene.add(
        shape_by_name("plate_1x4"),
        1,
        np.array([[1, 0, 0, hub[0] - 50], [0, 1, 0, hub[1] + 8], [0, 0, 1, hub[2]], [0, 0, 0, 1.0]]),
    )
    assert p in scene.connections.neighbours(blade)
    assert len(scene.connections.edges_of(blade)) == 2  # two of the blade's studs
    assert len(scene.components()) == 1


def test_headlight_side_stud_faces_out_below_the_top() -> None:
    scene = Scene()
    light = scene.add(
        shape_by_name("brick_1x1_headlight"),
        1,
        np.eye(4) @ np.block([[rot_y(2), np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]),
    )
    side = next(s.index for s in scene[light].shape.snaps if abs(s.axis[1]) < 0.5)
    assert scene[light].shape.snaps[side].position[1] == HEADLIGHT_STUD_Y
    assert np.allclose(_world(scene, light, side)[:3, 1], [0, 0, -1])  # after the half turn: forwards (-Z)
    tile = shape_by_name("tile_1x1")
    t = _mate(scene, tile, 0, _world(scene, light, side))
    assert scene[t].bounds[1, 1] <= 0.0  # nothing rises above the brick's top face
    assert scene.connections.neighbours(t) == {light}
    assert remove(scene, t, 0)


def test_vehicle_parts_survive_ldraw_round_trip() -> None:
    scene = Scene()
    scene.add(shape_by_name("plate_2x16"), 4, np.eye(4))
    scene.add(
        shape_by_name("brick_1x1_headlight"),
        14,
        np.array([[1, 0, 0, -150], [0, 1, 0, 32], [0, 0, 1, 10], [0, 0, 0, 1.0]]),
    )
    back = scene_from_text(scene_to_text(scene, name="t", kind="mpd"))
    assert [i.shape.name for i in back.instances()] == ["plate_2x16", "brick_1x1_headlight"]
    assert back.edges() == scene.edges()


def test_vehicle_parts_build_without_importing_the_catalog() -> None:
    # The catalog imports vehicle_parts; the reverse would be an import cycle.
    code = (
        "import sys; from common.bricks.vehicle_parts import VEHICLE_FACTORIES; VEHICLE_FACTORIES[0](); "
        "assert 'common.bricks.catalog' not in sys.modules, 'vehicle_parts imported the catalog'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
