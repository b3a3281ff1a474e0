from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.shape import COLLISION_MARGIN, BrickShape, Polarity

# The RC parts' studs and anti-studs in their LDraw part frames (../shared/reference/ldraw-parts.md):
# (x, y, z) and the insertion direction, -Y up. The catalog frame is LDraw's turned half about Z.
_WING_3X6_STUDS = [(20, 0, z) for z in (-50, -30, -10, 10, 30, 50)] + [(0, 0, z) for z in (10, 30, 50)]
_CUT_CORNER = [(20, 20), (0, 0), (0, 20), (-20, 0), (-20, 20), (-20, -20)]
LDRAW_TABLE: dict[str, dict[str, list[tuple[tuple[int, int, int], tuple[int, int, int]]]]] = {
    "wing_3x6_right": {
        "studs": [(p, (0, -1, 0)) for p in _WING_3X6_STUDS],
        "anti_studs": [((20, 8, z), (0, -1, 0)) for z in (-50, -30, -10, 10, 30, 50)]
        + [((0, 8, z), (0, -1, 0)) for z in (-10, 10, 30, 50)]
        + [((-20, 8, 50), (0, -1, 0))],
    },
    "wing_2x4_left": {
        "studs": [((-10, 0, z), (0, -1, 0)) for z in (-30, -10, 10, 30)],
        "anti_studs": [((-10, 8, z), (0, -1, 0)) for z in (-30, -10, 10, 30)] + [((10, 8, 30), (0, -1, 0))],
    },
    "wing_2x3_right": {
        "studs": [((10, 0, z), (0, -1, 0)) for z in (-20, 0, 20)],
        "anti_studs": [((10, 8, z), (0, -1, 0)) for z in (-20, 0, 20)] + [((-10, 8, 20), (0, -1, 0))],
    },
    "plate_3x3_cut": {
        "studs": [((x, 0, z), (0, -1, 0)) for x, z in _CUT_CORNER],
        "anti_studs": [((x, 8, z), (0, -1, 0)) for x, z in _CUT_CORNER],
    },
    "bracket_1x2_1x4": {
        "studs": [((x, 0, 0), (0, -1, 0)) for x in (-10, 10)]
        + [((x, 10, -14), (0, 0, -1)) for x in (-30, -10, 10, 30)],
        "anti_studs": [((x, 8, 0), (0, -1, 0)) for x in (-10, 10)],
    },
    "plate_1x1_clip": {"studs": [((0, 0, 0), (0, -1, 0))], "anti_studs": [((0, 8, 0), (0, -1, 0))]},
}
# LDraw top outlines (x, z) at y = 0.
LDRAW_OUTLINES = {
    "wing_3x6_right": [(30, 60), (-30, 60), (10, -60), (30, -60)],
    "wing_2x4_left": [(20, 40), (-20, 40), (-20, -40), (0, -40)],
    "wing_2x3_right": [(20, 30), (-20, 30), (0, -30), (20, -30)],
    "plate_3x3_cut": [(-30, -30), (-10, -30), (30, 10), (30, 30), (-30, 30)],
}
FLIP = np.diag([-1.0, -1.0, 1.0])
"""LDraw part frame to catalog frame (and back): a half turn about Z."""


def snap_rows(shape: BrickShape, polarity: Polarity) -> set[tuple[float, ...]]:
    """(position, axis) of a shape's snaps of one polarity, in LDraw numbers (axis: out of the stud)."""
    rows = set()
    for snap in shape.snaps:
        if snap.polarity == polarity:
            # A stud's frame +Y points out of it; an anti-stud's into its part, i.e. out of the mated stud.
            position, direction = FLIP @ snap.position, FLIP @ snap.axis
            rows.add(tuple(np.round(np.concatenate([position, direction]), 6).tolist()))
    return rows


def table_rows(entries: list[tuple[tuple[int, int, int], tuple[int, int, int]]]) -> set[tuple[float, ...]]:
    return {tuple(float(v) for v in (*p, *d)) for p, d in entries}


@pytest.mark.parametrize("name", list(LDRAW_TABLE))
def test_studs_are_where_the_ldraw_part_has_them(name: str) -> None:
    assert snap_rows(shape_by_name(name), Polarity.STUD) == table_rows(LDRAW_TABLE[name]["studs"])


@pytest.mark.parametrize("name", list(LDRAW_TABLE))
def test_anti_studs_are_ldcads(name: str) -> None:
    assert snap_rows(shape_by_name(name), Polarity.ANTI_STUD) == table_rows(LDRAW_TABLE[name]["anti_studs"])


@pytest.mark.parametrize("name", list(LDRAW_OUTLINES))
def test_flat_parts_have_the_ldraw_outline(name: str) -> None:
    shape = shape_by_name(name)
    top = np.asarray(shape.mesh.vertices)
    top = top[np.isclose(top[:, 1], 0.0)]
    corners = {tuple(np.round((FLIP @ v)[[0, 2]], 6).tolist()) for v in top}
    outline = {(float(x), float(z)) for x, z in LDRAW_OUTLINES[name]}
    assert outline <= corners  # the prism's top corners (stud cylinders add their own rings)
    xs, zs = zip(*outline, strict=True)
    assert shape.bbox[0][[0, 2]].tolist() == [-max(xs), min(zs)]
    assert shape.bbox[1][[0, 2]].tolist() == [-min(xs), max(zs)]


def test_wings_run_along_z() -> None:
    for name in ("wing_3x6_right", "wing_2x4_left", "wing_2x3_right"):
        extent = np.ptp(shape_by_name(name).bbox, axis=0)
        assert extent[2] > extent[0], name


def test_cut_corner_is_at_ldraw_plus_x_minus_z() -> None:
    # LDraw (+X, -Z) is the catalog's (-X, -Z): nothing of the plate is near the cut corner.
    shape = shape_by_name("plate_3x3_cut")
    for element in shape.collision:
        assert not ((element.vertices[:, 0] < -20) & (element.vertices[:, 2] < -20)).any()
    assert ((shape.mesh.vertices[:, 0] > 20) & (shape.mesh.vertices[:, 2] < -20)).any()


def test_bracket_upright_hangs_on_the_minus_z_side() -> None:
    # LDraw: the 1x4 upright spans x -40..40, y 0..20, z -14..-10, in front of the 1x2 plate.
    shape = shape_by_name("bracket_1x2_1x4")
    upright = [e for e in shape.collision if np.isclose(e.vertices[:, 0].min(), -40 + COLLISION_MARGIN)]
    assert len(upright) == 1
    lo, hi = upright[0].vertices.min(axis=0), upright[0].vertices.max(axis=0)
    assert np.allclose(lo, [-40 + COLLISION_MARGIN, -20 + COLLISION_MARGIN, -14 + COLLISION_MARGIN])
    assert np.allclose(hi, [40 - COLLISION_MARGIN, -COLLISION_MARGIN, -10 - COLLISION_MARGIN])


def test_clip_ring_is_on_the_minus_z_side_with_its_bore_along_x() -> None:
    # LDraw: bore centre (0, 2, -20), axis X, outer radius 8 (x -4..4), collar radius 6 to x = +-8.
    shape = shape_by_name("plate_1x1_clip")
    ring = [e for e in shape.collision if e.vertices[:, 2].max() < -11]  # not the arm to the plate
    assert len(ring) == 2, "the ring and its collar lie beyond the plate's -Z face"
    verts = np.concatenate([e.vertices for e in ring])
    centre_zy = (verts[:, [2, 1]].min(axis=0) + verts[:, [2, 1]].max(axis=0)) / 2
    assert np.allclose(centre_zy, [-20.0, -2.0])
    assert np.isclose(verts[:, 0].max(), 8 - COLLISION_MARGIN) and np.isclose(
        verts[:, 0].min(), -8 + COLLISION_MARGIN
    )
    assert shape.bbox[0, 2] == -28.0 and shape.bbox[0, 1] == -10.0 and shape.bbox[1, 1] == 6.0
