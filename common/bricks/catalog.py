"""The part catalog: every shape generated in code, with stable class ids and LDraw part numbers."""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence

from common.bricks.geometry import (
    assemble_shape,
    box_element,
    box_mesh,
    hollow_box_elements,
    make_snaps,
    ngon,
    plate_part,
    rect,
    side_prism,
    snap_frames,
)
from common.bricks.rotations import rot_x
from common.bricks.shape import PLATE_HEIGHT, BrickShape
from common.bricks.vehicle_parts import VEHICLE_FACTORIES
from common.errors import UnknownShapeError


def _from_ldraw(points: Sequence[tuple[float, float]]) -> list[tuple[float, float]]:
    """LDraw part-frame (x, z) points in the catalog frame: LDraw's -Y-up frame turned half about Z."""
    return [(-x, z) for x, z in points]


_Table = dict[str, list[tuple[float, float]]]

# The four flat RC parts in LDraw's own numbers (docs/ldraw.md, "The RC parts"): top outline, studs,
# LDCad anti-studs and underside tube centres, all (x, z) in the part's LDraw frame.
_WING_3X6_RIGHT: _Table = {
    "outline": [(30.0, 60.0), (-30.0, 60.0), (10.0, -60.0), (30.0, -60.0)],
    "studs": [(20.0, z) for z in (-50.0, -30.0, -10.0, 10.0, 30.0, 50.0)]
    + [(0.0, z) for z in (10.0, 30.0, 50.0)],
    "anti_studs": [(20.0, z) for z in (-50.0, -30.0, -10.0, 10.0, 30.0, 50.0)]
    + [(0.0, z) for z in (-10.0, 10.0, 30.0, 50.0)]
    + [(-20.0, 50.0)],
    "tubes": [(10.0, z) for z in (-40.0, -20.0, 0.0, 20.0, 40.0)] + [(-10.0, 20.0), (-10.0, 40.0)],
}
_WING_2X4_LEFT: _Table = {
    "outline": [(20.0, 40.0), (-20.0, 40.0), (-20.0, -40.0), (0.0, -40.0)],
    "studs": [(-10.0, z) for z in (-30.0, -10.0, 10.0, 30.0)],
    "anti_studs": [(-10.0, z) for z in (-30.0, -10.0, 10.0, 30.0)] + [(10.0, 30.0)],
    "tubes": [(0.0, -20.0), (0.0, 0.0), (0.0, 20.0)],
}
_WING_2X3_RIGHT: _Table = {
    "outline": [(20.0, 30.0), (-20.0, 30.0), (0.0, -30.0), (20.0, -30.0)],
    "studs": [(10.0, z) for z in (-20.0, 0.0, 20.0)],
    "anti_studs": [(10.0, z) for z in (-20.0, 0.0, 20.0)] + [(-10.0, 20.0)],
    "tubes": [(0.0, -10.0), (0.0, 10.0)],
}
_CUT_CORNER_STUDS = [(20.0, 20.0), (0.0, 0.0), (0.0, 20.0), (-20.0, 0.0), (-20.0, 20.0), (-20.0, -20.0)]
_PLATE_3X3_CUT: _Table = {
    "outline": [(-30.0, -30.0), (-10.0, -30.0), (30.0, 10.0), (30.0, 30.0), (-30.0, 30.0)],
    "studs": _CUT_CORNER_STUDS,
    "anti_studs": _CUT_CORNER_STUDS,
    "tubes": [(10.0, 10.0), (-10.0, 10.0), (-10.0, -10.0)],
}


def rc_plate(class_id: int, name: str, part: str, description: str, table: _Table) -> BrickShape:
    """A wing or the cut-corner plate of the RC set, built from its LDraw numbers."""
    outline, studs, anti_studs, tubes = (
        _from_ldraw(table[k]) for k in ("outline", "studs", "anti_studs", "tubes")
    )
    return plate_part(class_id, name, part, description, outline, studs, anti_studs, tubes)


def bracket_1x2_1x4(class_id: int) -> BrickShape:
    """Bracket 1 x 2 - 1 x 4 (2436): a 1 x 2 plate whose -Z edge carries a 1 x 4 plate hanging down.

    The upright's 4 studs face -Z from its face at z = -14, 10 LDU below the top, as in LDraw's 2436a.
    """
    plate_lo, plate_hi = (-20.0, -PLATE_HEIGHT, -10.0), (20.0, 0.0, 10.0)
    wall_lo, wall_hi = (-40.0, -20.0, -14.0), (40.0, 0.0, -10.0)
    top = snap_frames((x, 0.0, 0.0) for x in (-10.0, 10.0))
    side = snap_frames(((x, -10.0, -14.0) for x in (-30.0, -10.0, 10.0, 30.0)), rot_x(-1))
    bottom = snap_frames((x, -PLATE_HEIGHT, 0.0) for x in (-10.0, 10.0))
    return assemble_shape(
        "bracket_1x2_1x4",
        class_id,
        "2436",
        "Bracket 1 x 2 - 1 x 4 (side studs)",
        [box_mesh(plate_lo, plate_hi), box_mesh(wall_lo, wall_hi)],
        [*hollow_box_elements(plate_lo, plate_hi), box_element(wall_lo, wall_hi)],
        make_snaps(top + side, bottom),
    )


CLIP_CENTRE = (-20.0, -2.0)
"""(z, y) of the clip ring's bore axis (along X) on 4081b: on the plate's -Z side, 2 LDU below its top."""


def plate_1x1_clip(class_id: int) -> BrickShape:
    """Plate 1 x 1 with Clip Light (4081b): a ring on the -Z side, its bore along X (an unsupported snap).

    The ring (outer radius 8, x -4..4) has an open-stud collar (radius 6) out to x = +-8 and joins the
    plate's -Z face by a short arm; the clip is geometry only, as LTRON treats clips.
    """
    plate_lo, plate_hi = (-10.0, -PLATE_HEIGHT, -10.0), (10.0, 0.0, 10.0)
    cz, cy = CLIP_CENTRE
    ring, ring_element = side_prism([(z + cz, y + cy) for z, y in ngon(8.0)], -4.0, 4.0)
    collar, collar_element = side_prism([(z + cz, y + cy) for z, y in ngon(6.0)], -8.0, 8.0)
    arm_lo, arm_hi = (-4.0, cy - 4.0, cz + 6.0), (4.0, cy + 4.0, -10.0)
    return assemble_shape(
        "plate_1x1_clip",
        class_id,
        "4081b",
        "Plate 1 x 1 with Clip Light",
        [box_mesh(plate_lo, plate_hi), ring, collar, box_mesh(arm_lo, arm_hi)],
        [*hollow_box_elements(plate_lo, plate_hi), ring_element, collar_element, box_element(arm_lo, arm_hi)],
        make_snaps(snap_frames([(0.0, 0.0, 0.0)]), snap_frames([(0.0, -PLATE_HEIGHT, 0.0)])),
    )


# Stable class ids: never renumber; append new shapes with new ids (0 means "no brick").
_FACTORIES: tuple[Callable[[], BrickShape], ...] = (
    lambda: rect(1, "3024", 1, 1, 1),
    lambda: rect(2, "3023", 2, 1, 1),
    lambda: rect(3, "3710", 4, 1, 1),
    lambda: rect(4, "3666", 6, 1, 1),
    lambda: rect(5, "3460", 8, 1, 1),
    lambda: rect(6, "3022", 2, 2, 1),
    lambda: rect(7, "3021", 3, 2, 1),
    lambda: rect(8, "3020", 4, 2, 1),
    lambda: rect(9, "3795", 6, 2, 1),
    lambda: rect(10, "3034", 8, 2, 1),
    lambda: rect(11, "3031", 4, 4, 1),
    lambda: rect(12, "3032", 6, 4, 1),
    lambda: rect(13, "3005", 1, 1, 3),
    lambda: rect(14, "3004", 2, 1, 3),
    lambda: rect(15, "3010", 4, 1, 3),
    lambda: rect(16, "3009", 6, 1, 3),
    lambda: rect(17, "3008", 8, 1, 3),
    lambda: rect(18, "3003", 2, 2, 3),
    lambda: rect(19, "3002", 3, 2, 3),
    lambda: rect(20, "3001", 4, 2, 3),
    lambda: rect(21, "2456", 6, 2, 3),
    lambda: rc_plate(22, "wing_3x6_right", "54383", "Wing 3 x 6 Right", _WING_3X6_RIGHT),
    lambda: rc_plate(23, "wing_2x4_left", "41770", "Wing 2 x 4 Left", _WING_2X4_LEFT),
    lambda: rc_plate(24, "plate_3x3_cut", "2450", "Plate 3 x 3 without Corner", _PLATE_3X3_CUT),
    lambda: rc_plate(25, "wing_2x3_right", "43722", "Wing 2 x 3 Right", _WING_2X3_RIGHT),
    lambda: bracket_1x2_1x4(26),
    lambda: plate_1x1_clip(27),
    *VEHICLE_FACTORIES,
)

RC_SHAPES: tuple[str, ...] = (
    "wing_3x6_right",
    "wing_2x4_left",
    "plate_3x3_cut",
    "wing_2x3_right",
    "bracket_1x2_1x4",
    "plate_1x1_clip",
)
"""The six parts of LTRON's random-construction (RC-k) datasets, in LTRON's order."""

# LDraw retired plain 4081 in favour of 4081b (the variant LTRON uses); accept the old names on import.
_ALIASES = {"4081": "4081b", "4081a": "4081b"}


class Catalog:
    """Lookup tables over the generated shapes; build once with `catalog()`."""

    def __init__(self, shapes: Sequence[BrickShape]) -> None:
        self.shapes = tuple(sorted(shapes, key=lambda s: s.class_id))
        self.by_name = {s.name: s for s in self.shapes}
        self.by_id = {s.class_id: s for s in self.shapes}
        self.by_ldraw = {s.ldraw_part: s for s in self.shapes}
        if len(self.by_name) != len(self.shapes) or len(self.by_id) != len(self.shapes):
            raise ValueError("catalog shapes must have unique names and class ids")

    @property
    def max_class_id(self) -> int:
        """Largest class id (the insert action's shape range is 0..max_class_id)."""
        return self.shapes[-1].class_id


@functools.cache
def catalog() -> Catalog:
    """The catalog, generated on first use (tens of milliseconds) and shared afterwards."""
    return Catalog([make() for make in _FACTORIES])


def all_shapes() -> tuple[BrickShape, ...]:
    """Every shape, in class-id order."""
    return catalog().shapes


def shape_by_name(name: str) -> BrickShape:
    """Shape by catalog name (e.g. "brick_2x4"); UnknownShapeError if absent."""
    try:
        return catalog().by_name[name]
    except KeyError:
        raise UnknownShapeError(
            f"unknown shape name {name!r}; known: {', '.join(catalog().by_name)}"
        ) from None


def shape_by_id(class_id: int) -> BrickShape:
    """Shape by stable class id (1-based); UnknownShapeError if absent."""
    try:
        return catalog().by_id[int(class_id)]
    except KeyError:
        raise UnknownShapeError(
            f"unknown shape class id {class_id} (valid: 1..{catalog().max_class_id})"
        ) from None


def shape_by_ldraw(part: str) -> BrickShape:
    """Shape by LDraw part number, with or without ".dat", any case; aliases such as 4081b accepted."""
    key = part.strip().lower().replace("\\", "/").rsplit("/", 1)[-1]
    key = key.removesuffix(".dat")
    key = _ALIASES.get(key, key)
    try:
        return catalog().by_ldraw[key]
    except KeyError:
        raise UnknownShapeError(f"unknown LDraw part {part!r}: not in the InstructioNet catalog") from None
