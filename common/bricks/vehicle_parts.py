"""Parametric approximations of the RC-Vehicles parts (class ids 28 and up; stable, never renumbered).

Every shape here stands for a real LDraw part (its number is ``ldraw_part``) but is built from a few
boxes, octagonal prisms and side-profile prisms, low-poly on purpose. The conventions are the catalog's
(`common.bricks.shape`): +Y up, LDU, collision elements shrunk by 0.5 LDU, studs (+) and anti-studs (-)
with their insertion axis along the frame's +Y, pointing out of the stud's brick and into the other one.

Snap kinds beyond studs are `common.bricks.shape.SnapKind` members: ``WHEEL_PIN`` (axle plate pins and
wheel hubs), ``TIRE`` (wheel rims and tyre bores), ``HINGE`` (hinge plate 4315 and canopy 2483) and
``ROTOR_PIN`` (tile 2460 and propeller 2479); a connection needs the same kind and opposite polarities.

Wheel-like parts keep LDraw's convention of an axis along local Z through the origin, so exported files
show them the right way round; the other parts keep the catalog's "origin at the centre of the top
face". Clips, bars and the antenna tip carry no snap (LTRON treats them as unsupported too). See
docs/vehicles.md for how each part approximates the real one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import trimesh

from common.bricks.geometry import (
    SOLID_FLOOR,
    assemble_shape,
    box_element,
    box_mesh,
    clip_polygon,
    grid_positions,
    hollow_box_elements,
    lattice_tubes,
    ngon,
    prism_element,
    prism_mesh,
    rect,
    side_prism,
    snap_frames,
    underside_elements,
    wedge,
)
from common.bricks.rotations import rot_x, rot_z, transform
from common.bricks.shape import (
    COLLISION_MARGIN,
    PLATE_HEIGHT,
    STUD_PITCH,
    BrickShape,
    ConvexElement,
    Polarity,
    Snap,
    SnapKind,
)

# Short names for the kinds, used throughout this module and by the vehicle generator.
STUD, WHEEL_PIN, TIRE, HINGE, ROTOR_PIN = (
    SnapKind.STUD,
    SnapKind.WHEEL_PIN,
    SnapKind.TIRE,
    SnapKind.HINGE,
    SnapKind.ROTOR_PIN,
)

SIDES = 8
"""Sections of every round part (octagons with flats facing the axes, so quarter turns are symmetries)."""

# Snap frame rotations: they turn the frame's +Y (insertion axis) onto the named local direction.
AXIS_UP = np.eye(3)
AXIS_POS_X = rot_z(-1)
AXIS_NEG_X = rot_z(1)
AXIS_POS_Z = rot_x(1)
AXIS_NEG_Z = rot_x(-1)

_Entry = tuple[SnapKind, Polarity, np.ndarray]


# ------------------------------------------------------------------------------------ builders


def _frame(position: Sequence[float], rotation: np.ndarray = AXIS_UP) -> np.ndarray:
    return transform(rotation, np.asarray(position, dtype=np.float64))


def _snaps(entries: Sequence[_Entry]) -> tuple[Snap, ...]:
    """Number snaps: studs (+) first, then other male kinds, then anti-studs, then other female kinds."""
    order = sorted(range(len(entries)), key=lambda i: (-int(entries[i][1]), entries[i][0] != STUD, i))
    return tuple(Snap(n, entries[i][0], entries[i][1], entries[i][2]) for n, i in enumerate(order))


def _grid(kind: SnapKind, polarity: Polarity, cells: Sequence[tuple[float, float]], y: float) -> list[_Entry]:
    return [(kind, polarity, f) for f in snap_frames((x, y, z) for x, z in cells)]


def _build(
    name: str,
    class_id: int,
    part: str,
    description: str,
    body: Sequence[trimesh.Trimesh],
    collision: Sequence[ConvexElement],
    entries: Sequence[_Entry],
    decoration: Sequence[trimesh.Trimesh] = (),
) -> BrickShape:
    """A shape from body meshes, collision elements and snaps; stud cylinders are added for kind "stud".

    decoration: geometry that is drawn but never collides (pins, masts' caps, hinge fingers).
    """
    return assemble_shape(name, class_id, part, description, body, collision, _snaps(entries), decoration)


def _rotated(mesh: trimesh.Trimesh, rotation: np.ndarray) -> trimesh.Trimesh:
    out = mesh.copy()
    out.apply_transform(transform(rotation))
    return out


def _rotated_element(element: ConvexElement, rotation: np.ndarray) -> ConvexElement:
    return ConvexElement(element.vertices @ rotation.T)


# Building a prism along local Y and turning it: rot_x(1) takes +Y onto +Z.
_Y_TO_Z = rot_x(1)


def _cylinder_y(
    radius: float, y_lo: float, y_hi: float, centre: tuple[float, float] = (0.0, 0.0)
) -> tuple[trimesh.Trimesh, ConvexElement]:
    """Octagonal prism along Y centred on (x, z) = centre."""
    ring = [(x + centre[0], z + centre[1]) for x, z in ngon(radius)]
    return prism_mesh(ring, y_lo, y_hi), prism_element(ring, y_lo, y_hi)


def _cylinder_z(radius: float, z_lo: float, z_hi: float) -> tuple[trimesh.Trimesh, ConvexElement]:
    """Octagonal prism along Z through the origin."""
    # Built along Y over [-z_hi, -z_lo]; rot_x(1) maps y -> z, and the octagon is symmetric in its plane.
    mesh, element = _cylinder_y(radius, z_lo, z_hi)
    return _rotated(mesh, _Y_TO_Z), _rotated_element(element, _Y_TO_Z)


def _ring_z(
    r_in: float, r_out: float, z_lo: float, z_hi: float
) -> tuple[list[trimesh.Trimesh], list[ConvexElement]]:
    """An octagonal ring (tyre) along Z: one convex quadrilateral prism per side, so the bore stays free."""
    inner, outer = ngon(r_in), ngon(r_out)
    meshes, elements = [], []
    for k in range(SIDES):
        j = (k + 1) % SIDES
        quad = [inner[k], outer[k], outer[j], inner[j]]
        meshes.append(_rotated(prism_mesh(quad, z_lo, z_hi), _Y_TO_Z))
        elements.append(_rotated_element(prism_element(quad, z_lo, z_hi), _Y_TO_Z))
    return meshes, elements


def _frustum_y(r_lo: float, r_hi: float, y_lo: float, y_hi: float) -> tuple[trimesh.Trimesh, ConvexElement]:
    """Octagonal frustum along Y (cones): radius r_lo at y_lo, r_hi at y_hi."""
    pts = [(x, y_lo, z) for x, z in ngon(r_lo)] + [(x, y_hi, z) for x, z in ngon(r_hi)]
    mesh = trimesh.convex.convex_hull(np.array(pts))
    m = COLLISION_MARGIN
    inset = [(x, y_lo + m, z) for x, z in ngon(r_lo - m)] + [(x, y_hi - m, z) for x, z in ngon(r_hi - m)]
    return mesh, ConvexElement(np.array(inset))


def _hollow_side_prism(
    outline_zy: Sequence[tuple[float, float]], x_lo: float, x_hi: float
) -> tuple[trimesh.Trimesh, list[ConvexElement]]:
    """A side prism whose flat, whole-cell base takes studs: solid above the stud band, walls and tubes in it.

    Returns the drawn body and the collision elements.
    """
    body, _ = side_prism(outline_zy, x_lo, x_hi)
    zs, ys = [z for z, _ in outline_zy], [y for _, y in outline_zy]
    bottom = min(ys)
    window = [
        (min(zs), bottom + SOLID_FLOOR),
        (max(zs), bottom + SOLID_FLOOR),
        (max(zs), max(ys)),
        (min(zs), max(ys)),
    ]
    _, core = side_prism(clip_polygon(outline_zy, window), x_lo, x_hi)
    base = [(x_lo, min(zs)), (x_hi, min(zs)), (x_hi, max(zs)), (x_lo, max(zs))]
    tubes, pins = lattice_tubes(round((x_hi - x_lo) / STUD_PITCH), round((max(zs) - min(zs)) / STUD_PITCH))
    centre = ((x_lo + x_hi) / 2, (min(zs) + max(zs)) / 2)
    tubes, pins = ([(x + centre[0], z + centre[1]) for x, z in ps] for ps in (tubes, pins))
    return body, [core, *underside_elements(base, bottom, tubes, pins)]


def _box(lo: Sequence[float], hi: Sequence[float]) -> tuple[trimesh.Trimesh, ConvexElement]:
    return box_mesh(lo, hi), box_element(lo, hi)


# ------------------------------------------------------------------------------------ body fill


def _rect(class_id: int, part: str, nx: int, nz: int, plates: int) -> Callable[[], BrickShape]:
    return lambda: rect(class_id, part, nx, nz, plates)


# ------------------------------------------------------------------------------------ wheels


AXLE_PIN_X = 22.0
"""|x| of the wheel-pin snaps of the axle plate: the pins start 2 LDU outside the 2x2 plate."""
AXLE_PIN_Y = -5.0
"""y of the wheel pins: inside the plate's thickness, as in LDraw's 4600 (5 LDU below the top)."""


def axle_plate(class_id: int) -> BrickShape:
    """Plate 2 x 2 with 2 Wheel Pins (4600): a 2x2 plate with a pin sticking out on each side (+-X)."""
    lo, hi = (-20.0, -PLATE_HEIGHT, -20.0), (20.0, 0.0, 20.0)
    cells = grid_positions(2, 2)
    entries = _grid(STUD, Polarity.STUD, cells, 0.0) + _grid(STUD, Polarity.ANTI_STUD, cells, -PLATE_HEIGHT)
    entries += [
        (WHEEL_PIN, Polarity.STUD, _frame((AXLE_PIN_X, AXLE_PIN_Y, 0.0), AXIS_POS_X)),
        (WHEEL_PIN, Polarity.STUD, _frame((-AXLE_PIN_X, AXLE_PIN_Y, 0.0), AXIS_NEG_X)),
    ]
    # The pins are drawn but do not collide: a wheel's hub surrounds them.
    pins = []
    for sign in (1.0, -1.0):
        pin, _ = _cylinder_y(3.0, 20.0, 20.0 + 16.0)
        pins.append(_rotated(pin, rot_z(-1) if sign > 0 else rot_z(1)))
        pins[-1].apply_translation((0.0, AXLE_PIN_Y, 0.0))
    return _build(
        "axle_plate_2x2",
        class_id,
        "4600",
        "Plate 2 x 2 with 2 Wheel Pins",
        [box_mesh(lo, hi)],
        hollow_box_elements(lo, hi),
        entries,
        pins,
    )


def wheel(class_id: int, name: str, part: str, description: str, radius: float, width: float) -> BrickShape:
    """A wheel rim: octagonal prism along Z; hub (wheel_pin -) on its -Z face, rim (tire +) at the centre."""
    body, element = _cylinder_z(radius, -width / 2, width / 2)
    entries: list[_Entry] = [
        (WHEEL_PIN, Polarity.ANTI_STUD, _frame((0.0, 0.0, -width / 2), AXIS_POS_Z)),
        (TIRE, Polarity.STUD, _frame((0.0, 0.0, 0.0), AXIS_POS_Z)),
    ]
    return _build(name, class_id, part, description, [body], [element], entries)


def tire(
    class_id: int, name: str, part: str, description: str, r_in: float, r_out: float, width: float
) -> BrickShape:
    """A tyre: octagonal ring along Z whose bore fits its wheel; bore (tire -) at the centre."""
    meshes, elements = _ring_z(r_in, r_out, -width / 2, width / 2)
    entries: list[_Entry] = [(TIRE, Polarity.ANTI_STUD, _frame((0.0, 0.0, 0.0), AXIS_POS_Z))]
    return _build(name, class_id, part, description, meshes, elements, entries)


def fender(class_id: int) -> BrickShape:
    """Mudguard 2 x 4 with arches (3788): a 2x2 plate in the middle, raised arches over both wheels.

    Across X (4 studs), 2 deep along Z. The arch tops (1 plate, studs on top) sit one plate higher than
    the centre plate; below them is the open wheel arch.
    """
    centre_lo, centre_hi = (-20.0, -16.0, -20.0), (20.0, -8.0, 20.0)
    parts = [_box(centre_lo, centre_hi)]
    arch_cells: list[tuple[float, float]] = []
    for sign in (1.0, -1.0):
        lo = (20.0 if sign > 0 else -40.0, -8.0, -20.0)
        hi = (40.0 if sign > 0 else -20.0, 0.0, 20.0)
        parts.append(_box(lo, hi))
        arch_cells += [(30.0 * sign, -10.0), (30.0 * sign, 10.0)]
    centre_cells = grid_positions(2, 2)
    entries = (
        _grid(STUD, Polarity.STUD, arch_cells, 0.0)
        + _grid(STUD, Polarity.STUD, centre_cells, -8.0)
        + _grid(STUD, Polarity.ANTI_STUD, centre_cells, -16.0)
    )
    return _build(
        "fender_2x4",
        class_id,
        "3788",
        "Car Mudguard 2 x 4 with Arches",
        [m for m, _ in parts],
        [*hollow_box_elements(centre_lo, centre_hi), *(e for _, e in parts[1:])],
        entries,
    )


# ------------------------------------------------------------------------------------ cabins


def windscreen(
    class_id: int,
    name: str,
    part: str,
    description: str,
    width: int,
    profile: Sequence[tuple[float, float]],
    top_rows: Sequence[float],
) -> BrickShape:
    """A windscreen simplified to its side profile (z, y) extruded across `width` studs; front is -Z.

    Anti-studs on the whole base footprint, studs on the top rows listed (z of each row).
    """
    half = width * 10.0
    body, collision = _hollow_side_prism(profile, -half, half)
    zs = [p[0] for p in profile]
    depth = round((max(zs) - min(zs)) / 20.0)
    bottom = min(p[1] for p in profile)
    xs = [x for x, _ in grid_positions(width, 1)]
    base = [(x, z) for x, z in grid_positions(width, depth)]
    entries = _grid(STUD, Polarity.ANTI_STUD, base, bottom)
    entries += _grid(STUD, Polarity.STUD, [(x, z) for z in top_rows for x in xs], 0.0)
    return _build(name, class_id, part, description, [body], collision, entries)


def block(
    class_id: int, name: str, part: str, description: str, nx: int, nz: int, height: float
) -> BrickShape:
    """A part simplified to its bounding box with a full stud grid on top and below (panels)."""
    half = np.array([nx * 10.0, 0.0, nz * 10.0])
    lo, hi = -half - [0.0, height, 0.0], half
    cells = grid_positions(nx, nz)
    entries = _grid(STUD, Polarity.STUD, cells, 0.0) + _grid(STUD, Polarity.ANTI_STUD, cells, -height)
    return _build(name, class_id, part, description, [box_mesh(lo, hi)], hollow_box_elements(lo, hi), entries)


CANOPY_HEIGHT = 88.0
"""LDU height of the helicopter canopy 2483 (3 2/3 bricks)."""
CANOPY_PROFILE = [(-30.0, -CANOPY_HEIGHT), (30.0, -CANOPY_HEIGHT), (30.0, 0.0), (-5.0, 0.0), (-30.0, -40.0)]


def canopy(class_id: int) -> BrickShape:
    """Windscreen 4 x 4 x 3 2/3 Helicopter (2483): a bubble profile hanging from a hinge at its rear top.

    It has no studs: its only connection is the hinge (-) at the rear face, axis -Z (it slides off
    forwards), mated with the hinge plate 4315.
    """
    body, _ = side_prism(CANOPY_PROFILE, -40.0, 40.0)
    # The real canopy is a hollow bubble whose rim stands over the studs below it: the collision stops
    # SOLID_FLOOR above the rim.
    window = [
        (-40.0, -CANOPY_HEIGHT + SOLID_FLOOR),
        (40.0, -CANOPY_HEIGHT + SOLID_FLOOR),
        (40.0, 0.0),
        (-40.0, 0.0),
    ]
    _, element = side_prism(clip_polygon(CANOPY_PROFILE, window), -40.0, 40.0)
    entries: list[_Entry] = [(HINGE, Polarity.ANTI_STUD, _frame((0.0, -4.0, 30.0), AXIS_NEG_Z))]
    return _build(
        "canopy_4x4", class_id, "2483", "Windscreen 4 x 4 x 3 2/3 Helicopter", [body], [element], entries
    )


def hinge_plate(class_id: int) -> BrickShape:
    """Hinge plate 1 x 4 (4315): a 1x4 plate with a finger hinge (+) on its front face (axis -Z)."""
    lo, hi = (-40.0, -PLATE_HEIGHT, -10.0), (40.0, 0.0, 10.0)
    cells = grid_positions(4, 1)
    entries = _grid(STUD, Polarity.STUD, cells, 0.0) + _grid(STUD, Polarity.ANTI_STUD, cells, -PLATE_HEIGHT)
    entries.append((HINGE, Polarity.STUD, _frame((0.0, -4.0, -10.0), AXIS_NEG_Z)))
    return _build(
        "hinge_plate_1x4",
        class_id,
        "4315",
        "Hinge Plate 1 x 4 with Fingers",
        [box_mesh(lo, hi)],
        hollow_box_elements(lo, hi),
        entries,
    )


# ------------------------------------------------------------------------------------ wings, tail


# Wing 3 x 8 (50304 right, 50305 left), in the simulator frame (LDraw x is mirrored): the full 8-stud
# row at x = -20, then rows of 5 and 2 studs towards the root at +Z.
_WING_3X8_RIGHT = [(-30.0, -80.0), (-30.0, 80.0), (30.0, 80.0), (30.0, 40.0), (-10.0, -80.0)]
_WING_3X8_LEFT = [(-x, z) for x, z in reversed(_WING_3X8_RIGHT)]


def jet_plate(class_id: int) -> BrickShape:
    """Plate 1 x 2 with Jet Engine (3475, now LDraw 3475b): the engine hangs beside the plate on +X."""
    plate_lo, plate_hi = (-10.0, -PLATE_HEIGHT, -20.0), (10.0, 0.0, 20.0)
    engine_mesh, engine = _cylinder_z(10.0, -30.0, 30.0)
    offset = np.array([22.0, -4.0, 0.0])
    engine_mesh.apply_translation(offset)
    engine = ConvexElement(engine.vertices + offset)
    pylon = box_mesh((10.0, -6.0, -8.0), (14.0, -2.0, 8.0))
    cells = grid_positions(1, 2)
    entries = _grid(STUD, Polarity.STUD, cells, 0.0) + _grid(STUD, Polarity.ANTI_STUD, cells, -PLATE_HEIGHT)
    return _build(
        "plate_1x2_jet",
        class_id,
        "3475",
        "Plate 1 x 2 with Jet Engine",
        [box_mesh(plate_lo, plate_hi), engine_mesh],
        [*hollow_box_elements(plate_lo, plate_hi), engine],
        entries,
        [pylon],
    )


def wing_cutout(class_id: int) -> BrickShape:
    """Wing 3 x 4 with 1 x 2 Cutout (4859): a trapezoid, 4 wide at the rear, notched in the rear middle."""
    y_lo, y_hi = -PLATE_HEIGHT, 0.0
    pieces = [
        [(-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)],
        [(-20.0, -20.0), (-20.0, 40.0), (-40.0, 40.0)],
        [(20.0, -20.0), (40.0, 40.0), (20.0, 40.0)],
    ]
    cells = grid_positions(2, 2)
    entries = _grid(STUD, Polarity.STUD, cells, 0.0) + _grid(STUD, Polarity.ANTI_STUD, cells, y_lo)
    return _build(
        "wing_3x4_cutout",
        class_id,
        "4859",
        "Wing 3 x 4 with 1 x 2 Cutout",
        [prism_mesh(p, y_lo, y_hi) for p in pieces],
        [
            *(prism_element(p, y_lo + SOLID_FLOOR, y_hi) for p in pieces),
            *underside_elements(pieces[0], y_lo, [(0.0, 0.0)]),
        ],
        entries,
    )


TAIL_HEIGHT = 72.0
TAIL_PROFILE = [(-40.0, -TAIL_HEIGHT), (40.0, -TAIL_HEIGHT), (40.0, 0.0), (0.0, 0.0)]


def tail(class_id: int) -> BrickShape:
    """Tail 4 x 1 x 3 (3479): a swept fin, 1 wide, 4 long at its base (front -Z), 2 studs on its top."""
    body, collision = _hollow_side_prism(TAIL_PROFILE, -10.0, 10.0)
    entries = _grid(STUD, Polarity.ANTI_STUD, [(0.0, z) for z in (-30.0, -10.0, 10.0, 30.0)], -TAIL_HEIGHT)
    entries += _grid(STUD, Polarity.STUD, [(0.0, 10.0), (0.0, 30.0)], 0.0)
    return _build("tail_4x1x3", class_id, "3479", "Tail 4 x 1 x 3", [body], collision, entries)


# ------------------------------------------------------------------------------------ rotor

ROTOR_PIN_HEIGHT = 24.0
"""LDU the propeller hub stands above the top of the pin tile."""


def pin_tile(class_id: int) -> BrickShape:
    """Tile 2 x 2 with Pin (2460): no top studs, a vertical rotor pin (+) in the middle of the top."""
    lo, hi = (-20.0, -PLATE_HEIGHT, -20.0), (20.0, 0.0, 20.0)
    cells = grid_positions(2, 2)
    entries = _grid(STUD, Polarity.ANTI_STUD, cells, -PLATE_HEIGHT)
    entries.append((ROTOR_PIN, Polarity.STUD, _frame((0.0, 0.0, 0.0))))
    pin, _ = _cylinder_y(3.0, 0.0, ROTOR_PIN_HEIGHT)
    return _build(
        "tile_2x2_pin",
        class_id,
        "2460",
        "Tile 2 x 2 with Pin",
        [box_mesh(lo, hi)],
        hollow_box_elements(lo, hi),
        entries,
        [pin],
    )


def propeller(class_id: int) -> BrickShape:
    """Propeller 4 Blade 5 Diameter (2479): a hub on the rotor pin and four blades with 2 studs each.

    The hub centre sits on a lattice corner of the tile below, so the blade studs (at 20 and 40 LDU
    from the centre along +-X and +-Z) are on the half-shifted lattice; 1-wide plates on them make
    longer rotor blades.
    """
    hub_mesh, hub = _cylinder_y(8.0, -ROTOR_PIN_HEIGHT, 0.0)
    blade_x = _box((-50.0, -4.0, -6.0), (50.0, 0.0, 6.0))
    blade_z = _box((-6.0, -4.0, -50.0), (6.0, 0.0, 50.0))
    studs = [(d, 0.0) for d in (-40.0, -20.0, 20.0, 40.0)] + [(0.0, d) for d in (-40.0, -20.0, 20.0, 40.0)]
    entries = _grid(STUD, Polarity.STUD, studs, 0.0)
    entries.append((ROTOR_PIN, Polarity.ANTI_STUD, _frame((0.0, -ROTOR_PIN_HEIGHT, 0.0))))
    return _build(
        "propeller_4_blade",
        class_id,
        "2479",
        "Propeller 4 Blade 5 Diameter",
        [hub_mesh, blade_x[0], blade_z[0]],
        [hub, blade_x[1], blade_z[1]],
        entries,
    )


# ------------------------------------------------------------------------------------ doodads

HEADLIGHT_STUD_Y = -10.0
"""y of the headlight brick's side stud: a 1x1 plate on it spans y -20..0, inside the brick's height."""


def headlight(class_id: int) -> BrickShape:
    """Brick 1 x 1 with Headlight (4070): top stud, bottom anti-stud and a side stud facing +Z."""
    lo, hi = (-10.0, -24.0, -10.0), (10.0, 0.0, 10.0)
    entries: list[_Entry] = [
        (STUD, Polarity.STUD, _frame((0.0, 0.0, 0.0))),
        (STUD, Polarity.STUD, _frame((0.0, HEADLIGHT_STUD_Y, 10.0), AXIS_POS_Z)),
        (STUD, Polarity.ANTI_STUD, _frame((0.0, -24.0, 0.0))),
    ]
    return _build(
        "brick_1x1_headlight",
        class_id,
        "4070",
        "Brick 1 x 1 with Headlight",
        [box_mesh(lo, hi)],
        hollow_box_elements(lo, hi),
        entries,
    )


def round_part(
    class_id: int, name: str, part: str, description: str, height: float, top_stud: bool, cone: bool = False
) -> BrickShape:
    """A round 1x1 part (octagonal prism, or a frustum for the cone) with its anti-stud below."""
    # The collision starts SOLID_FLOOR above the bottom: the stud below sits in the round hollow there.
    if cone:
        body, _ = _frustum_y(10.0, 6.0, -height, 0.0)
        _, element = _frustum_y(10.0 + (6.0 - 10.0) * SOLID_FLOOR / height, 6.0, -height + SOLID_FLOOR, 0.0)
    else:
        body, _ = _cylinder_y(10.0, -height, 0.0)
        _, element = _cylinder_y(10.0, -height + SOLID_FLOOR, 0.0)
    entries: list[_Entry] = [(STUD, Polarity.ANTI_STUD, _frame((0.0, -height, 0.0)))]
    if top_stud:
        entries.append((STUD, Polarity.STUD, _frame((0.0, 0.0, 0.0))))
    return _build(name, class_id, part, description, [body], [element], entries)


def tile_1x1(class_id: int) -> BrickShape:
    """Tile 1 x 1 (3070): a 1x1 plate with a smooth top (anti-stud only)."""
    lo, hi = (-10.0, -PLATE_HEIGHT, -10.0), (10.0, 0.0, 10.0)
    entries = [(STUD, Polarity.ANTI_STUD, _frame((0.0, -PLATE_HEIGHT, 0.0)))]
    return _build(
        "tile_1x1", class_id, "3070", "Tile 1 x 1", [box_mesh(lo, hi)], hollow_box_elements(lo, hi), entries
    )


def jumper(class_id: int) -> BrickShape:
    """Plate 1 x 2 with 1 Stud (jumper, 3794): one centred stud on top, two anti-studs below."""
    lo, hi = (-20.0, -PLATE_HEIGHT, -10.0), (20.0, 0.0, 10.0)
    entries: list[_Entry] = [(STUD, Polarity.STUD, _frame((0.0, 0.0, 0.0)))]
    entries += _grid(STUD, Polarity.ANTI_STUD, grid_positions(2, 1), -PLATE_HEIGHT)
    return _build(
        "plate_1x2_jumper",
        class_id,
        "3794",
        "Plate 1 x 2 with 1 Stud (Jumper)",
        [box_mesh(lo, hi)],
        hollow_box_elements(lo, hi),
        entries,
    )


ANTENNA_MAST = 88.0


def antenna(class_id: int) -> BrickShape:
    """Antenna 1 x 4 (3957): a 1x1 base (anti-stud below) and a thin mast with no snap at its tip."""
    lo, hi = (-10.0, -PLATE_HEIGHT, -10.0), (10.0, 0.0, 10.0)
    mast_mesh, mast = _cylinder_y(2.5, 0.0, ANTENNA_MAST)
    entries = [(STUD, Polarity.ANTI_STUD, _frame((0.0, -PLATE_HEIGHT, 0.0)))]
    collision = [*hollow_box_elements(lo, hi), mast]
    return _build(
        "antenna_1x4", class_id, "3957", "Antenna 1 x 4", [box_mesh(lo, hi), mast_mesh], collision, entries
    )


# ------------------------------------------------------------------------------------ the table

# Windscreen side profiles (z, y), front at -Z; the top face is y = 0.
_SCREEN_2X4X2 = [(-20.0, -48.0), (20.0, -48.0), (20.0, 0.0), (0.0, 0.0)]
_SCREEN_3X4 = [(-30.0, -32.0), (30.0, -32.0), (30.0, 0.0), (10.0, 0.0)]
_SCREEN_3X4_CURVED = [(-30.0, -32.0), (30.0, -32.0), (30.0, 0.0), (10.0, 0.0), (-22.0, -20.0)]
_SCREEN_VERTICAL = [(-20.0, -48.0), (20.0, -48.0), (20.0, 0.0), (-20.0, 0.0)]

# Stable class ids, never renumbered: append new shapes with new ids.
VEHICLE_FACTORIES: tuple[Callable[[], BrickShape], ...] = (
    # body fill (LTRON's brick_fill sizes missing from the base catalog)
    _rect(28, "4477", 10, 1, 1),
    _rect(29, "60479", 12, 1, 1),
    _rect(30, "3832", 10, 2, 1),
    _rect(31, "2445", 12, 2, 1),
    _rect(32, "4282", 16, 2, 1),
    _rect(33, "3035", 8, 4, 1),
    _rect(34, "3029", 12, 4, 1),
    _rect(35, "6111", 10, 1, 3),
    _rect(36, "6112", 12, 1, 3),
    _rect(37, "3007", 8, 2, 3),
    _rect(38, "3006", 10, 2, 3),
    # chassis and wheels
    lambda: axle_plate(39),
    lambda: wheel(40, "wheel_small", "4624", "Wheel Rim 6.4 x 8", 10.0, 16.0),
    lambda: wheel(41, "wheel_large", "6014", "Wheel Rim 11 x 12 with Notched Hole", 14.0, 28.0),
    lambda: tire(42, "tire_small", "3641", "Tyre 6/50 x 8 Offset Tread", 10.0, 17.5, 15.0),
    lambda: tire(43, "tire_medium", "4084", "Tyre 8/75 x 8 Offset Tread", 10.0, 25.0, 20.0),
    lambda: tire(44, "tire_large", "6015", "Tyre 21 x 12 Offset Tread", 14.0, 26.0, 28.0),
    lambda: fender(45),
    # windscreens and panels
    lambda: windscreen(46, "windscreen_2x4x2", "3823", "Windscreen 2 x 4 x 2", 4, _SCREEN_2X4X2, (10.0,)),
    lambda: windscreen(47, "windscreen_3x4", "2437", "Windscreen 3 x 4 x 1 1/3", 4, _SCREEN_3X4, (20.0,)),
    lambda: windscreen(
        48, "windscreen_3x4_curved", "4866", "Windscreen 3 x 4 x 1 1/3 Curved", 4, _SCREEN_3X4_CURVED, (20.0,)
    ),
    lambda: windscreen(
        49, "windscreen_2x4x2_vertical", "4594", "Windscreen 2 x 4 x 2 Vertical", 4, _SCREEN_VERTICAL, (10.0,)
    ),
    lambda: block(50, "panel_1x4x3", "4215", "Panel 1 x 4 x 3", 4, 1, 72.0),
    lambda: canopy(51),
    lambda: hinge_plate(52),
    lambda: block(53, "panel_1x2x2", "4864", "Panel 1 x 2 x 2", 2, 1, 48.0),
    # wings and tail
    lambda: wedge(54, "wing_3x8_right", "50304", "Wing 3 x 8 Right", 3, 8, _WING_3X8_RIGHT),
    lambda: wedge(55, "wing_3x8_left", "50305", "Wing 3 x 8 Left", 3, 8, _WING_3X8_LEFT),
    lambda: jet_plate(56),
    lambda: wing_cutout(57),
    lambda: tail(58),
    # rotor
    lambda: pin_tile(59),
    lambda: propeller(60),
    # doodads
    lambda: headlight(61),
    lambda: round_part(62, "cone_1x1", "4589", "Cone 1 x 1", 24.0, top_stud=True, cone=True),
    lambda: round_part(63, "brick_1x1_round", "3062", "Brick 1 x 1 Round", 24.0, top_stud=True),
    lambda: round_part(64, "plate_1x1_round", "6141", "Plate 1 x 1 Round", 8.0, top_stud=True),
    lambda: tile_1x1(65),
    lambda: round_part(66, "tile_1x1_round", "98138", "Tile 1 x 1 Round", 8.0, top_stud=False),
    lambda: jumper(67),
    lambda: antenna(68),
)
"""Factories of the vehicle parts, appended to the catalog's table (class ids 28..68)."""
