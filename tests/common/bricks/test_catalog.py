from __future__ import annotations

import re

import numpy as np
import pytest

from common.bricks.catalog import (
    RC_SHAPES,
    Catalog,
    all_shapes,
    catalog,
    shape_by_id,
    shape_by_ldraw,
    shape_by_name,
)
from common.bricks.geometry import grid_positions
from common.bricks.rotations import ORTHOGONAL_ROTATIONS, rot_y
from common.bricks.shape import (
    COLLISION_MARGIN,
    PLATE_HEIGHT,
    STUD_HEIGHT,
    STUD_PITCH,
    BrickShape,
    Polarity,
    SnapKind,
)
from common.errors import InstructioNetError, UnknownShapeError

# The stable identity of the foundation shapes: class id, catalog name, LDraw part. Never renumber;
# later shapes (the RC-Vehicles parts) append ids after these.
EXPECTED = [
    (1, "plate_1x1", "3024"),
    (2, "plate_1x2", "3023"),
    (3, "plate_1x4", "3710"),
    (4, "plate_1x6", "3666"),
    (5, "plate_1x8", "3460"),
    (6, "plate_2x2", "3022"),
    (7, "plate_2x3", "3021"),
    (8, "plate_2x4", "3020"),
    (9, "plate_2x6", "3795"),
    (10, "plate_2x8", "3034"),
    (11, "plate_4x4", "3031"),
    (12, "plate_4x6", "3032"),
    (13, "brick_1x1", "3005"),
    (14, "brick_1x2", "3004"),
    (15, "brick_1x4", "3010"),
    (16, "brick_1x6", "3009"),
    (17, "brick_1x8", "3008"),
    (18, "brick_2x2", "3003"),
    (19, "brick_2x3", "3002"),
    (20, "brick_2x4", "3001"),
    (21, "brick_2x6", "2456"),
    (22, "wing_3x6_right", "54383"),
    (23, "wing_2x4_left", "41770"),
    (24, "plate_3x3_cut", "2450"),
    (25, "wing_2x3_right", "43722"),
    (26, "bracket_1x2_1x4", "2436"),
    (27, "plate_1x1_clip", "4081b"),
]
NAMES = [name for _, name, _ in EXPECTED]
ALL_NAMES = [s.name for s in all_shapes()]
RECT = re.compile(r"^(plate|brick)_(\d+)x(\d+)$")

# Stud footprint (studs along x, along z) of every non-rectangular shape; rect shapes follow their bbox.
FOOTPRINTS = {
    "wing_3x6_right": (3, 6),
    "wing_2x4_left": (2, 4),
    "plate_3x3_cut": (3, 3),
    "wing_2x3_right": (2, 3),
    "bracket_1x2_1x4": (2, 1),
    "plate_1x1_clip": (1, 1),
}
BRACKET_SIDE_Y = -10.0
"""The documented exception: the bracket's side studs sit mid-height on its 20-LDU upright (y = -10)."""


def footprint(shape: BrickShape) -> tuple[int, int]:
    if shape.name in FOOTPRINTS:
        return FOOTPRINTS[shape.name]
    ext = (shape.bbox[1] - shape.bbox[0]) / STUD_PITCH
    return round(float(ext[0])), round(float(ext[2]))


def rounded_set(points: np.ndarray) -> set[tuple[float, ...]]:
    return set(map(tuple, np.round(points, 3).tolist()))


def snap_set(shape: BrickShape, r: np.ndarray) -> set[tuple[float, ...]]:
    rows = np.column_stack([shape.snap_positions @ r.T, shape.snap_axes @ r.T, shape.snap_polarities])
    return rounded_set(rows)


def mesh_symmetries(shape: BrickShape) -> tuple[int, ...]:
    """Rotations mapping the visual mesh's vertex set and the snap set onto themselves."""
    verts = np.asarray(shape.mesh.vertices)
    base_v, base_s = rounded_set(verts), snap_set(shape, np.eye(3))
    return tuple(
        i
        for i, r in enumerate(ORTHOGONAL_ROTATIONS)
        if rounded_set(verts @ r.T) == base_v and snap_set(shape, r) == base_s
    )


@pytest.fixture(scope="module")
def shapes() -> tuple[BrickShape, ...]:
    return all_shapes()


# ------------------------------------------------------------------------- identity


def test_identity_table_is_stable(shapes: tuple[BrickShape, ...]) -> None:
    assert [(s.class_id, s.name, s.ldraw_part) for s in shapes[: len(EXPECTED)]] == EXPECTED


def test_ids_and_names_unique_and_dense(shapes: tuple[BrickShape, ...]) -> None:
    ids = [s.class_id for s in shapes]
    assert ids == list(range(1, len(shapes) + 1))  # 0 is reserved for "no brick"
    assert len({s.name for s in shapes}) == len(shapes)
    assert len({s.ldraw_part for s in shapes}) == len(shapes)
    assert catalog().max_class_id == len(shapes)


def test_catalog_is_built_once() -> None:
    assert catalog() is catalog()
    assert shape_by_name("brick_2x4") is shape_by_id(20)


def test_catalog_rejects_duplicates(shapes: tuple[BrickShape, ...]) -> None:
    with pytest.raises(ValueError, match="unique"):
        Catalog([shapes[0], shapes[0]])


def test_rc_shapes_are_ltron_parts_in_order() -> None:
    assert [shape_by_name(n).ldraw_part for n in RC_SHAPES] == [
        "54383",
        "41770",
        "2450",
        "43722",
        "2436",
        "4081b",
    ]


@pytest.mark.parametrize("class_id, name, part", [(s.class_id, s.name, s.ldraw_part) for s in all_shapes()])
def test_lookups_agree(class_id: int, name: str, part: str) -> None:
    shape = shape_by_name(name)
    assert shape_by_id(class_id) is shape
    assert shape_by_ldraw(part) is shape
    assert shape_by_ldraw(part + ".dat") is shape
    assert shape_by_ldraw(part.upper() + ".DAT") is shape


@pytest.mark.parametrize(
    "text", ["3001", "3001.dat", "3001.DAT", " 3001.dat ", "parts/3001.dat", "parts\\3001.DAT"]
)
def test_shape_by_ldraw_forms(text: str) -> None:
    assert shape_by_ldraw(text).name == "brick_2x4"


@pytest.mark.parametrize("text", ["4081b", "4081B.DAT", "4081", "4081.dat", "4081a"])
def test_shape_by_ldraw_clip_plate_aliases(text: str) -> None:
    assert shape_by_ldraw(text).name == "plate_1x1_clip"


def test_unknown_ldraw_part() -> None:
    with pytest.raises(UnknownShapeError, match=r"unknown LDraw part '9999\.dat'") as info:
        shape_by_ldraw("9999.dat")
    assert isinstance(info.value, InstructioNetError)
    assert isinstance(info.value, KeyError)
    assert str(info.value).startswith("unknown LDraw part")  # not quoted like a bare KeyError


def test_unknown_name_lists_known_names() -> None:
    with pytest.raises(UnknownShapeError, match="unknown shape name 'brick_9x9'") as info:
        shape_by_name("brick_9x9")
    assert "brick_2x4" in str(info.value)


@pytest.mark.parametrize("bad", [0, -1, "max + 1", 10**6])
def test_unknown_class_id(bad: int | str) -> None:
    top = catalog().max_class_id
    value = top + 1 if bad == "max + 1" else int(bad)
    with pytest.raises(UnknownShapeError, match=rf"unknown shape class id {value} \(valid: 1\.\.{top}\)"):
        shape_by_id(value)


# ------------------------------------------------------------------------- geometry


@pytest.mark.parametrize("name", NAMES)
def test_snaps_on_the_lattice(name: str) -> None:
    shape = shape_by_name(name)
    nx, nz = footprint(shape)
    grid = {(x, z) for x, z in grid_positions(nx, nz)}
    assert shape.snaps, "every shape has snaps"
    for snap in shape.snaps:
        x, y, z = snap.position.tolist()
        if abs(snap.axis[1]) > 0.999:  # vertical snap: (x, z) on the footprint's stud grid
            assert (x, z) in grid, (name, snap.index, snap.position)
            assert y % 4 == 0
        else:
            assert name == "bracket_1x2_1x4", f"{name} has a horizontal snap"
            assert y == BRACKET_SIDE_Y
            assert x in {gx for gx, _ in grid_positions(4, 1)}  # the 1x4 upright's stud grid
            assert z == -14.0


@pytest.mark.parametrize("name", ALL_NAMES)
def test_stud_snaps_on_the_half_pitch_grid(name: str) -> None:
    # Every shape, later ones included: studs and anti-studs sit on the 10-LDU half-pitch grid across
    # their axis, and on plate quarters (4 LDU) along a vertical axis (side studs: 2 LDU, see above).
    for snap in shape_by_name(name).snaps:
        if snap.kind != SnapKind.STUD:
            continue
        x, y, z = snap.position.tolist()
        if abs(snap.axis[1]) > 0.999:
            assert x % 10 == 0 and z % 10 == 0 and y % 4 == 0, (name, snap.index, snap.position)
        else:
            across = z if abs(snap.axis[0]) > 0.999 else x
            assert across % 10 == 0 and y % 2 == 0, (name, snap.index, snap.position)


@pytest.mark.parametrize("name", ALL_NAMES)
def test_snap_frames_are_unit_axis_aligned(name: str) -> None:
    shape = shape_by_name(name)
    for i, snap in enumerate(shape.snaps):
        assert snap.index == i
        assert snap.kind == SnapKind.STUD or name not in NAMES
        r = snap.frame[:3, :3]
        assert np.array_equal(r @ r.T, np.eye(3))
        assert np.isclose(np.linalg.det(r), 1.0)
        assert np.array_equal(snap.frame[3], [0, 0, 0, 1])
        assert np.isclose(np.linalg.norm(snap.axis), 1.0)
        assert np.count_nonzero(snap.axis) == 1
        assert np.array_equal(
            snap.release_direction, -snap.axis if snap.polarity == Polarity.STUD else snap.axis
        )
    assert np.array_equal(shape.snap_positions, [s.position for s in shape.snaps])
    assert np.array_equal(shape.snap_axes, [s.axis for s in shape.snaps])


@pytest.mark.parametrize("name", NAMES)
def test_studs_on_top_anti_studs_below(name: str) -> None:
    shape = shape_by_name(name)
    vertical = [s for s in shape.snaps if s.axis[1] == 1]
    studs = [s for s in vertical if s.polarity == Polarity.STUD]
    holes = [s for s in vertical if s.polarity == Polarity.ANTI_STUD]
    assert studs and holes
    assert all(s.position[1] == 0 for s in studs)  # LDraw origin: top face at y = 0
    height = 3 * PLATE_HEIGHT if name.startswith("brick") else PLATE_HEIGHT
    assert all(s.position[1] == -height for s in holes)
    # Every top stud has an anti-stud below it (the real wings have a few more anti-studs than studs).
    assert {tuple(s.position[[0, 2]]) for s in studs} <= {tuple(s.position[[0, 2]]) for s in holes}
    # Studs first, then anti-studs.
    pols = list(shape.snap_polarities)
    assert pols == sorted(pols, reverse=True)


@pytest.mark.parametrize("name", [n for n in ALL_NAMES if RECT.match(n)])
def test_rect_dimensions(name: str) -> None:
    shape = shape_by_name(name)
    nx, nz = footprint(shape)
    small, large = sorted((nx, nz))
    assert name.endswith(f"_{small}x{large}")
    assert len(shape.snaps) == 2 * nx * nz
    height = 3 * PLATE_HEIGHT if name.startswith("brick") else PLATE_HEIGHT
    assert np.array_equal(shape.bbox[0], [-nx * 10, -height, -nz * 10])
    assert np.array_equal(shape.bbox[1], [nx * 10, STUD_HEIGHT, nz * 10])
    # A solid core above the stud band, walls around the hollow underside, and one box per stud.
    boxes = [e for e in shape.collision if e.is_axis_box()]
    assert len(boxes) >= 1 + 4 + nx * nz
    lo = np.min([e.vertices.min(axis=0) for e in shape.collision], axis=0)
    hi = np.max([e.vertices.max(axis=0) for e in shape.collision], axis=0)
    assert np.allclose(lo, shape.bbox[0] + COLLISION_MARGIN)
    assert np.allclose(
        hi, [nx * 10 - COLLISION_MARGIN, STUD_HEIGHT - 2 * COLLISION_MARGIN, nz * 10 - COLLISION_MARGIN]
    )


@pytest.mark.parametrize("name", ALL_NAMES)
def test_collision_inside_mesh_bbox_and_thickness(name: str) -> None:
    shape = shape_by_name(name)
    for element in shape.collision:
        assert (element.vertices >= shape.bbox[0] + COLLISION_MARGIN - 1e-9).all()
        assert (element.vertices <= shape.bbox[1] - COLLISION_MARGIN + 1e-9).all()
    assert shape.extent_along(np.array([0.0, 1.0, 0.0])) == shape.bbox[1, 1] - shape.bbox[0, 1]
    assert shape.extent_along(np.array([0.0, -1.0, 0.0])) == shape.bbox[1, 1] - shape.bbox[0, 1]


def test_mesh_is_a_closed_surface_for_plain_parts() -> None:
    for name in ("brick_2x4", "plate_1x1", "wing_3x6_right", "plate_3x3_cut"):
        shape = shape_by_name(name)
        assert len(shape.mesh.faces) > 0
        # Body and studs are separate closed pieces.
        assert all(piece.is_watertight for piece in shape.mesh.split(only_watertight=False))


def test_bracket_has_side_facing_studs() -> None:
    bracket = shape_by_name("bracket_1x2_1x4")
    side = [s for s in bracket.snaps if abs(s.axis[1]) < 1e-9]
    assert len(side) == 4
    for snap in side:
        assert snap.polarity == Polarity.STUD
        assert np.array_equal(snap.axis, [0.0, 0.0, -1.0])
        assert snap.position[2] == -14.0  # the upright's outer face
    assert sorted(s.position[0] for s in side) == [-30.0, -10.0, 10.0, 30.0]
    # The side studs stand on the upright: inside its x/y span, on its -z face.
    upright = max(bracket.collision, key=lambda e: float(np.ptp(e.vertices[:, 1])))
    lo, hi = upright.vertices.min(axis=0), upright.vertices.max(axis=0)
    assert lo[2] == pytest.approx(-14.0 + COLLISION_MARGIN)
    for snap in side:
        assert lo[0] < snap.position[0] - 6 and snap.position[0] + 6 < hi[0]
        assert lo[1] < snap.position[1] - 6 and snap.position[1] + 6 < hi[1]
    assert bracket.bbox[0, 2] == -14.0 - STUD_HEIGHT


def test_clip_plate_clip_is_geometry_only() -> None:
    clip = shape_by_name("plate_1x1_clip")
    assert len(clip.snaps) == 2
    assert clip.bbox[0, 2] == -28.0  # the ring sticks out of the 1x1 footprint on the -z side
    assert clip.bbox[1, 2] == 10.0


# ------------------------------------------------------------------------- symmetry


@pytest.mark.parametrize("name", ALL_NAMES)
def test_symmetry_set_matches_transformed_mesh_and_snaps(name: str) -> None:
    shape = shape_by_name(name)
    assert shape.symmetry == mesh_symmetries(shape)
    assert shape.symmetry[0] == 0
    assert np.array_equal(shape.symmetry_rotations[0], np.eye(3))
    assert shape.symmetry_rotations.shape == (len(shape.symmetry), 3, 3)


@pytest.mark.parametrize("name", RC_SHAPES)
def test_rc_parts_are_asymmetric(name: str) -> None:
    assert shape_by_name(name).symmetry == (0,)


@pytest.mark.parametrize("name", ["plate_1x1", "plate_2x2", "plate_4x4", "brick_1x1", "brick_2x2"])
def test_square_parts_have_four_symmetries(name: str) -> None:
    shape = shape_by_name(name)
    assert len(shape.symmetry) == 4
    expected = {tuple(rot_y(k).ravel()) for k in range(4)}
    assert {tuple(r.ravel()) for r in shape.symmetry_rotations} == expected


@pytest.mark.parametrize(
    "name", ["plate_1x2", "plate_2x4", "brick_1x2", "brick_2x4", "plate_4x6", "brick_2x3"]
)
def test_oblong_parts_have_two_symmetries(name: str) -> None:
    shape = shape_by_name(name)
    assert len(shape.symmetry) == 2
    assert np.array_equal(shape.symmetry_rotations[1], rot_y(2))


def test_symmetry_maps_each_collision_element_set_onto_itself(shapes: tuple[BrickShape, ...]) -> None:
    for shape in shapes:
        base = sorted(tuple(sorted(map(tuple, np.round(e.vertices, 3).tolist()))) for e in shape.collision)
        for r in shape.symmetry_rotations:
            moved = sorted(
                tuple(sorted(map(tuple, np.round(e.vertices @ r.T, 3).tolist()))) for e in shape.collision
            )
            assert moved == base, shape.name


def test_non_symmetries_really_differ() -> None:
    # A quarter turn of a 2x4 is not a symmetry; verify it by the mesh, not by the recorded set.
    shape = shape_by_name("brick_2x4")
    verts = np.asarray(shape.mesh.vertices)
    assert rounded_set(verts @ rot_y(1).T) != rounded_set(verts)
