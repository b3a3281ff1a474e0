"""RC-Vehicles: LTRON's scripted vehicle grammar (``rc_vehicles.py``) over the parametric catalog.

A vehicle is built bottom-up in a construction frame (front towards -Z, X across, cells of 20 LDU,
layers of 8 LDU) and re-posed at the end so that the chassis plate (instance 1) is at the identity
pose, which turns the front to +X (the wheels hang below y = 0):

1. chassis: a 2-wide plate, 4..12 long, with two axle plates (4600) underneath, wheels (4624 or 6014)
   on their side pins and tyres (3641, 4084 or 6015) on the wheels;
2. fenders: two mudguards 3788 or filled layers, optionally widened to 4 studs;
3. body: lower wings (3x8 wings, cut-corner plates or jet engines) with ornaments, an optional bumper of
   headlight bricks (4070) with lights on their side studs, a lower body 1..9 plates high, a hood
   setback, a windscreen chosen by width, the rear body up to the roof and the roof;
4. roof ornament: none, a rotor (2460 + 2479 + blade plates), a tail (3479 + wings) or an antenna, and
   on 4-wide roofs (or bare ones) optional clip-plate stickouts with lights.

Bodies are filled by the greedy largest-part tiler in `common.data.tiler`. Every brick is placed at an
explicit lattice pose or by mating snaps, and kept only if it does not interpenetrate anything, connects
to the vehicle, and can slide out along one of its snaps at that moment; so the scene has one component
and can be taken apart in reverse insertion order under the motion rule (ids follow insertion order).

The sampler records the log2-probability (bits) of every shape choice and of every colour choice; their
negated means over many samples estimate the entropy of the generative process (`vehicle_entropy`).
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from common.bricks.catalog import shape_by_name
from common.bricks.colors import (
    RCV_BODY_COLORS,
    RCV_LIGHT_COLORS,
    RCV_TIRE_COLORS,
    RCV_WHEEL_COLORS,
    RCV_WINDSHIELD_COLORS,
)
from common.bricks.rotations import rot_y, transform
from common.bricks.shape import PLATE_HEIGHT, STUD_PITCH, BrickShape, Polarity
from common.bricks.vehicle_parts import HINGE, ROTOR_PIN, STUD, TIRE, WHEEL_PIN
from common.data.rc import GenerationError
from common.data.tiler import FILL_PARTS, greedy_layout, layer_steps, part_for, placement_pose
from common.scene.edits import mating_poses
from common.scene.scene import Scene

T = TypeVar("T")

SMALL_DOODADS = ("plate_1x1_round", "tile_1x1", "plate_1x1", "tile_1x1_round")
"""LTRON's 6141, 3070, 3024, 98138."""
TALL_DOODADS = ("cone_1x1", "brick_1x1_round")
"""LTRON's 4589, 3062."""

VEHICLE_SHAPES: tuple[str, ...] = tuple(
    dict.fromkeys(
        (
            *FILL_PARTS[1],
            *FILL_PARTS[3],
            "axle_plate_2x2",
            "wheel_small",
            "wheel_large",
            "tire_small",
            "tire_medium",
            "tire_large",
            "fender_2x4",
            "windscreen_2x4x2",
            "windscreen_3x4",
            "windscreen_3x4_curved",
            "windscreen_2x4x2_vertical",
            "panel_1x4x3",
            "canopy_4x4",
            "hinge_plate_1x4",
            "panel_1x2x2",
            "wing_3x8_right",
            "wing_3x8_left",
            "plate_3x3_cut",
            "plate_1x2_jet",
            "wing_3x4_cutout",
            "tail_4x1x3",
            "tile_2x2_pin",
            "propeller_4_blade",
            "brick_1x1_headlight",
            "plate_1x1_clip",
            *TALL_DOODADS,
            *SMALL_DOODADS,
            "plate_1x2_jumper",
            "antenna_1x4",
        )
    )
)
"""Every catalog shape a vehicle may contain (the dataset's class labels)."""

VEHICLE_COLORS: tuple[int, ...] = tuple(
    sorted({*RCV_BODY_COLORS, *RCV_WHEEL_COLORS, *RCV_TIRE_COLORS, *RCV_LIGHT_COLORS, *RCV_WINDSHIELD_COLORS})
)
"""Every LDraw colour a vehicle may use."""


@dataclass(frozen=True)
class VehicleConfig:
    """Parameters of the RC-Vehicles generator.

    Attributes:
        min_bricks: vehicles with fewer bricks are resampled (LTRON's smallest vehicles have 19).
        max_bricks: vehicles with more bricks are resampled (LTRON's largest have 73).
        max_attempts: whole-vehicle draws before GenerationError.
        rotor: allow the helicopter rotor roof ornament.
        bumper: probability of a headlight bumper (LTRON: 0.5; lower here to bring the mean size to ~31).
        roof_stickouts: probability of clip-plate stickouts on the roof (LTRON: 0.5; lowered likewise).
        lower_wings: probability of a lower-wing layer (LTRON: 0.4).
        wide_body: probability that the body widens from 2 to 4 studs (LTRON: 0.75; fewer 4-wide
            bodies bring the mean size to the paper's ~31, docs/vehicles.md).
        body_heights: probabilities of a lower body 1, 3, 6 or 9 plates high (LTRON: .1 .6 .2 .1;
            more tall bodies here keep the large vehicles that fewer wide bodies would lose).
        chassis_lengths: probabilities of a chassis 4, 6, 8, 10 or 12 studs long (LTRON: uniform;
            more of the shortest and longest here, for the same reason: a wider spread of sizes).
    """

    min_bricks: int = 19
    max_bricks: int = 73
    max_attempts: int = 100
    rotor: bool = True
    bumper: float = 0.3
    roof_stickouts: float = 0.3
    lower_wings: float = 0.4
    wide_body: float = 0.4
    body_heights: tuple[float, float, float, float] = (0.1, 0.5, 0.2, 0.2)
    chassis_lengths: tuple[float, float, float, float, float] = (0.25, 0.2, 0.15, 0.15, 0.25)

    def __post_init__(self) -> None:
        if not 1 <= self.min_bricks <= self.max_bricks:
            raise ValueError(f"need 1 <= min_bricks <= max_bricks, got {self.min_bricks}, {self.max_bricks}")
        if self.max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {self.max_attempts}")
        for name in ("bumper", "roof_stickouts"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name} must be a probability in (0, 1), got {getattr(self, name)}")


class _Failed(Exception):
    """A part could not be placed validly; the enclosing group (or the whole vehicle) is dropped."""


@dataclass(frozen=True)
class Windscreen:
    """Layout of one windscreen choice, in cells and plates relative to the cabin start z1 and body top.

    Attributes:
        shape: catalog name.
        depth: rows the windscreen occupies from z1.
        height: plates from the body top to the roof layer's bottom.
        rear: first row of the rear body.
        roof: first row of the roof.
        top: first row the roof ornaments may use.
    """

    shape: str
    depth: int
    height: int
    rear: int
    roof: int
    top: int


WIDE_WINDSCREENS: tuple[tuple[Windscreen, float], ...] = (
    (Windscreen("windscreen_2x4x2", 2, 6, 2, 1, 1), 0.3),
    (Windscreen("windscreen_3x4", 3, 4, 3, 1, 1), 0.1),
    (Windscreen("windscreen_3x4_curved", 3, 4, 3, 1, 1), 0.1),
    (Windscreen("windscreen_2x4x2_vertical", 2, 6, 2, 0, 0), 0.2),
    (Windscreen("panel_1x4x3", 1, 9, 3, 0, 0), 0.1),
    (Windscreen("canopy_4x4", 3, 10, 3, 4, 3), 0.2),
)
"""Windscreens of 4-wide bodies with LTRON's probabilities (the canopy hangs from a hinge plate)."""
NARROW_WINDSCREEN = Windscreen("panel_1x2x2", 1, 6, 3, 0, 0)
"""The one windscreen of 2-wide bodies (LTRON's 4864)."""


class _Builder:
    """A vehicle under construction: the scene, the random stream and the two log-probabilities (bits)."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.scene = Scene()
        self.shape_logp = 0.0
        self.color_logp = 0.0
        self._boxes: dict[int, np.ndarray] = {}  # instance -> (E, 2, 3) world AABBs of its collision

    # ------------------------------------------------------------------ choices

    def choose(self, options: Sequence[T], p: Sequence[float] | None = None, color: bool = False) -> T:
        """Draw one option (uniform unless p is given) and add its log2-probability to a total."""
        if p is None:
            k = int(self.rng.integers(len(options)))
            logp = -math.log2(len(options))
        else:
            probs = np.asarray(p, dtype=np.float64) / float(np.sum(p))
            k = int(self.rng.choice(len(options), p=probs))
            logp = math.log2(float(probs[k]))
        if color:
            self.color_logp += logp
        else:
            self.shape_logp += logp
        return options[k]

    def color_from(self, palette: Sequence[int]) -> int:
        """A colour of the palette; its probability is its share of the palette (duplicates allowed)."""
        k = int(self.rng.integers(len(palette)))
        value = palette[k]
        self.color_logp += math.log2(palette.count(value) / len(palette))
        return value

    # ------------------------------------------------------------------ placing

    def try_add(self, shape: BrickShape, color: int, pose: np.ndarray) -> int | None:
        """Add a brick if it is collision-free, connected and removable along some snap; else None."""
        scene = self.scene
        if scene.collision.static_hit(shape, pose) is not None:
            return None
        iid = scene.add(shape, color, pose, check_collision=False)
        if (len(scene) > 1 and not scene.connections.edges_of(iid)) or not self._removable(iid):
            scene.remove(iid)
            return None
        rot, trans = pose[:3, :3], pose[:3, 3]
        boxes = [e.vertices @ rot.T + trans for e in shape.collision]
        self._boxes[iid] = np.stack([np.stack([v.min(axis=0), v.max(axis=0)]) for v in boxes])
        return iid

    def add(self, shape: BrickShape | str, color: int, pose: np.ndarray) -> int:
        """try_add, raising _Failed on refusal."""
        shape = shape_by_name(shape) if isinstance(shape, str) else shape
        iid = self.try_add(shape, color, pose)
        if iid is None:
            raise _Failed(shape.name)
        return iid

    def _removable(self, iid: int) -> bool:
        inst = self.scene[iid]
        tried: set[tuple[float, ...]] = set()
        # One sweep per distinct release direction: snaps sharing one sweep the same volume.
        order = sorted(
            range(len(inst.shape.snaps)), key=lambda s: -float(inst.shape.snaps[s].release_direction[1])
        )
        for snap in order:
            direction = tuple(np.round(inst.pose[:3, :3] @ inst.shape.snaps[snap].release_direction, 6))
            if direction in tried:
                continue
            tried.add(direction)
            if self.scene.collision.slide_hit(inst.shape, inst.pose, snap, ignore=iid) is None:
                return True
        return False

    def remove_after(self, count: int) -> None:
        """Remove every brick added after the scene had `count` bricks (ids follow insertion order)."""
        for inst in self.scene.instances()[count:]:
            self.scene.remove(inst.id)
            del self._boxes[inst.id]

    @contextlib.contextmanager
    def optional(self) -> Iterator[None]:
        """A group of bricks kept whole or not at all: on _Failed, its bricks and choices are undone."""
        count, shape_logp, color_logp = len(self.scene), self.shape_logp, self.color_logp
        try:
            yield
        except _Failed:
            self.remove_after(count)
            self.shape_logp, self.color_logp = shape_logp, color_logp

    def world_frame(self, iid: int, snap: int) -> np.ndarray:
        """World frame of one snap of an instance."""
        inst = self.scene[iid]
        return inst.pose @ inst.shape.snaps[snap].frame

    def snaps_of(self, iid: int, kind: str, polarity: Polarity) -> list[int]:
        """Indices of an instance's snaps of one kind and polarity."""
        shape = self.scene[iid].shape
        return [s.index for s in shape.snaps if s.kind == kind and s.polarity == polarity]

    def mate(
        self,
        shape: BrickShape | str,
        color: int,
        snap: int,
        target: np.ndarray,
        facing: tuple[Sequence[float], Sequence[float]] | None = None,
    ) -> int:
        """Attach a brick by putting its snap on a world snap frame, trying the 4 rolls in order.

        facing: (local direction, world direction) the roll must satisfy (for asymmetric parts).
        """
        shape = shape_by_name(shape) if isinstance(shape, str) else shape
        for pose in mating_poses(shape, snap, target, np.eye(4)):
            pose = np.round(pose, 9)
            if facing is not None and not np.allclose(pose[:3, :3] @ np.asarray(facing[0]), facing[1]):
                continue
            iid = self.try_add(shape, color, pose)
            if iid is not None:
                return iid
        raise _Failed(shape.name)

    # ------------------------------------------------------------------ tiling

    def free_cells(self, x1: int, x2: int, k1: int, k2: int, z1: int, z2: int) -> np.ndarray:
        """(x2 - x1, z2 - z1) bool: cells whose centre at the layer's mid-height no brick occupies."""
        xs = (np.arange(x1, x2) + 0.5) * STUD_PITCH
        zs = (np.arange(z1, z2) + 0.5) * STUD_PITCH
        y = (k1 + k2) / 2 * PLATE_HEIGHT
        free = np.ones((len(xs), len(zs)), dtype=bool)
        if not self._boxes:
            return free
        boxes = np.concatenate(list(self._boxes.values()))
        lo, hi = boxes[:, 0], boxes[:, 1]
        rows = (lo[:, 1] < y) & (y < hi[:, 1])
        lo, hi = lo[rows], hi[rows]
        inside_x = (lo[:, None, 0] < xs[None, :]) & (xs[None, :] < hi[:, None, 0])  # (B, X)
        inside_z = (lo[:, None, 2] < zs[None, :]) & (zs[None, :] < hi[:, None, 2])  # (B, Z)
        taken = (inside_x[:, :, None] & inside_z[:, None, :]).any(axis=0)
        return free & ~taken

    def fill(self, x1: int, x2: int, k1: int, k2: int, z1: int, z2: int, color: int) -> list[int]:
        """Tile the free cells of one layer (1 or 3 plates high) with the largest parts that fit."""
        if x2 <= x1 or z2 <= z1:
            return []
        free = self.free_cells(x1, x2, k1, k2, z1, z2)
        out = []
        for placement in greedy_layout(free, k2 - k1):
            shape, rotation = part_for(placement.w, placement.l, k2 - k1)
            out.append(self.add(shape, color, placement_pose(x1, k2, z1, placement, rotation)))
        return out

    def stack(self, x1: int, x2: int, k1: int, k2: int, z1: int, z2: int, color: int) -> None:
        """Fill plates k1..k2 with brick layers first, then plate layers (LTRON's order)."""
        k = k1
        for step in layer_steps(k2 - k1):
            self.fill(x1, x2, k, k + step, z1, z2, color)
            k += step


def _pose(x: float, y: float, z: float, rotation: np.ndarray | None = None) -> np.ndarray:
    return transform(rotation, np.array([x, y, z], dtype=np.float64))


def _top_studs(b: _Builder, iid: int) -> list[int]:
    return [s for s in b.snaps_of(iid, STUD, Polarity.STUD) if b.scene[iid].shape.snaps[s].axis[1] > 0.5]


def _anti_stud(shape: str) -> int:
    return next(
        s.index for s in shape_by_name(shape).snaps if s.kind == STUD and s.polarity == Polarity.ANTI_STUD
    )


def _outer_stud(b: _Builder, iid: int, side: int) -> np.ndarray:
    """World frame of the top stud of a wing farthest out on one side (side = -1 left, +1 right)."""
    frames = [b.world_frame(iid, s) for s in _top_studs(b, iid)]
    return max(frames, key=lambda f: (side * f[0, 3], -f[2, 3]))


# ---------------------------------------------------------------------------- doodads


def _doodads(b: _Builder, targets: Sequence[np.ndarray], tall: bool | None = None) -> None:
    """One kind of light doodad on each target (tall: 4589/3062; small: 6141/3070/3024/98138)."""
    if tall is None:
        tall = b.choose((False, True))
    shape = b.choose(TALL_DOODADS if tall else SMALL_DOODADS)
    color = b.choose(RCV_LIGHT_COLORS, color=True)
    for frame in targets:
        b.mate(shape, color, _anti_stud(shape), frame)


def _stickouts(b: _Builder, palette: Sequence[int], targets: Sequence[tuple[np.ndarray, int]]) -> None:
    """Clip plates (4081) on studs with the clip facing out (side -1/+1), and doodads on their studs."""
    color = b.color_from(palette)
    clip = shape_by_name("plate_1x1_clip")
    tops = []
    for frame, side in targets:
        iid = b.mate(clip, color, _anti_stud("plate_1x1_clip"), frame, ((0.0, 0.0, -1.0), (side, 0.0, 0.0)))
        tops.append(b.world_frame(iid, _top_studs(b, iid)[0]))
    _doodads(b, tops)


def _stickups(b: _Builder, palette: Sequence[int], targets: Sequence[tuple[np.ndarray, int]]) -> None:
    """Headlight bricks (4070) on studs with the light facing out, and doodads on their side studs."""
    color = b.color_from(palette)
    lights = []
    for frame, side in targets:
        iid = b.mate(
            "brick_1x1_headlight",
            color,
            _anti_stud("brick_1x1_headlight"),
            frame,
            ((0.0, 0.0, 1.0), (side, 0.0, 0.0)),
        )
        lights.append(b.world_frame(iid, _side_stud(b, iid)))
    _doodads(b, lights)


def _side_stud(b: _Builder, iid: int) -> int:
    shape = b.scene[iid].shape
    return next(s.index for s in shape.snaps if s.polarity == Polarity.STUD and abs(s.axis[1]) < 0.5)


# ---------------------------------------------------------------------------- the grammar


@dataclass
class _Body:
    x1: int
    x2: int
    z1: int
    z2: int
    top: int
    """Current top of the body, in plates."""


def _chassis(b: _Builder, cfg: VehicleConfig, palette: Sequence[int]) -> tuple[_Body, tuple[int, int], str]:
    length = b.choose((4, 6, 8, 10, 12), cfg.chassis_lengths)
    z1, z2 = -length // 2, length // 2
    b.fill(-1, 1, 0, 1, z1, z2, b.color_from(palette))
    rear = b.choose(range(z1, -1))
    fore = b.choose(range(0, z2 - 1))
    axle_color = b.color_from(palette)
    axles = [b.add("axle_plate_2x2", axle_color, _pose(0.0, 0.0, (z + 1) * STUD_PITCH)) for z in (rear, fore)]
    spacing = fore - rear
    wheel = b.choose(("wheel_small", "wheel_large")) if spacing >= 3 else "wheel_small"
    if wheel == "wheel_large":
        tire = "tire_large"
    else:
        tire = b.choose(("tire_small", "tire_medium")) if spacing >= 3 else "tire_small"
    wheel_color = b.choose(RCV_WHEEL_COLORS, color=True)
    tire_color = b.choose(RCV_TIRE_COLORS, color=True)
    hub = _index(wheel, WHEEL_PIN, Polarity.ANTI_STUD)
    rim = _index(wheel, TIRE, Polarity.STUD)
    bore = _index(tire, TIRE, Polarity.ANTI_STUD)
    for axle in axles:
        for pin in b.snaps_of(axle, WHEEL_PIN, Polarity.STUD):
            w = b.mate(wheel, wheel_color, hub, b.world_frame(axle, pin))
            b.mate(tire, tire_color, bore, b.world_frame(w, rim))
    return _Body(-1, 1, z1, z2, 1), (rear, fore), tire


def _index(shape: str, kind: str, polarity: Polarity) -> int:
    return next(s.index for s in shape_by_name(shape).snaps if s.kind == kind and s.polarity == polarity)


def _fenders(
    b: _Builder, cfg: VehicleConfig, palette: Sequence[int], body: _Body, axles: tuple[int, int], tire: str
) -> None:
    color = b.color_from(palette)
    if tire in ("tire_medium", "tire_large"):  # LTRON raises the chassis for the large tyres
        b.fill(body.x1, body.x2, body.top, body.top + 1, body.z1, body.z2, color)
        body.top += 1
    style = b.choose(("mudguard", "fill"), (0.75, 0.25))
    if style == "mudguard":
        for z in axles:
            b.add("fender_2x4", color, _pose(0.0, (body.top + 2) * PLATE_HEIGHT, (z + 1) * STUD_PITCH))
    b.fill(body.x1, body.x2, body.top, body.top + 1, body.z1, body.z2, color)
    body.top += 1
    if b.choose((False, True), (1.0 - cfg.wide_body, cfg.wide_body)):
        body.x1, body.x2 = -2, 2
    b.fill(body.x1, body.x2, body.top, body.top + 1, body.z1, body.z2, color)
    body.top += 1


def _lower_wings(b: _Builder, palette: Sequence[int], body: _Body, body_color: int) -> None:
    """A pair of wings, cut-corner plates or jet engines in the next body layer, with ornaments."""
    width = body.x2 - body.x1
    style = b.choose(("wing", "cut", "jet") if width == 4 else ("wing", "cut"))
    color = body_color if b.choose((False, True), (0.25, 0.75), color=True) else b.color_from(palette)
    y = (body.top + 1) * PLATE_HEIGHT
    if style == "jet":
        z = (body.z2 - 1) * STUD_PITCH
        b.add("plate_1x2_jet", color, _pose((body.x1 + 0.5) * STUD_PITCH, y, z, rot_y(2)))
        b.add("plate_1x2_jet", color, _pose((body.x2 - 0.5) * STUD_PITCH, y, z))
        return
    first = b.choose(range(body.z1, body.z2 - 2))
    z = (first + 1.5) * STUD_PITCH
    if style == "wing":
        overlap = 1 if width == 2 else 2
        left = b.add("wing_3x8_right", color, _pose((body.x1 + overlap - 4) * STUD_PITCH, y, z, rot_y(1)))
        right = b.add("wing_3x8_left", color, _pose((body.x2 - overlap + 4) * STUD_PITCH, y, z, rot_y(-1)))
    else:
        # 2450's cut corner is at LDraw +X/-Z (our -X/-Z): turn it so each cut faces out and forward.
        left = b.add("plate_3x3_cut", color, _pose((body.x1 - 0.5) * STUD_PITCH, y, z))
        right = b.add("plate_3x3_cut", color, _pose((body.x2 + 0.5) * STUD_PITCH, y, z, rot_y(3)))
    ornament = b.choose(("none", "doodad", "stickout", "stickup"))
    targets = [(_outer_stud(b, left, -1), -1), (_outer_stud(b, right, 1), 1)]
    with b.optional():
        if ornament == "doodad":
            _doodads(b, [f for f, _ in targets], tall=False)
        elif ornament == "stickout":
            _stickouts(b, palette, targets)
        elif ornament == "stickup":
            _stickups(b, palette, targets)


def _bumper(b: _Builder, palette: Sequence[int], body: _Body, body_color: int) -> None:
    """A brick-high front bumper: headlight bricks (4070) in the front corners, facing forwards.

    Lights may go on their side studs; the rest of the layer is filled with bricks.
    """
    color = b.color_from(palette)
    y, z = (body.top + 3) * PLATE_HEIGHT, (body.z1 + 0.5) * STUD_PITCH
    lights = [
        b.add("brick_1x1_headlight", color, _pose((i + 0.5) * STUD_PITCH, y, z, rot_y(2)))
        for i in (body.x1, body.x2 - 1)
    ]
    if b.choose((False, True)):
        with b.optional():
            _doodads(b, [b.world_frame(i, _side_stud(b, i)) for i in lights], tall=False)
    b.fill(body.x1, body.x2, body.top, body.top + 3, body.z1, body.z2, body_color)
    body.top += 3


def _windscreen(b: _Builder, palette: Sequence[int], body: _Body, body_color: int) -> tuple[int, int]:
    """Windscreen, rear body and roof; returns (first roof-ornament row, roof top in plates)."""
    if body.x2 - body.x1 == 4:
        screens, probs = zip(*WIDE_WINDSCREENS, strict=True)
        screen = b.choose(screens, probs)
    else:
        screen = b.choose((NARROW_WINDSCREEN,))
    color = b.choose(RCV_WINDSHIELD_COLORS, color=True)
    z1, top = body.z1, body.top
    centre = (z1 + screen.depth / 2) * STUD_PITCH
    if screen.shape != "canopy_4x4":
        b.add(screen.shape, color, _pose(0.0, (top + screen.height) * PLATE_HEIGHT, centre))
    b.stack(body.x1, body.x2, top, top + screen.height, z1 + screen.rear, body.z2, body_color)
    roof_k = top + screen.height
    if screen.shape == "canopy_4x4":
        hinge = b.add(
            "hinge_plate_1x4",
            b.color_from(palette),
            _pose(0.0, (roof_k + 1) * PLATE_HEIGHT, (z1 + screen.rear + 0.5) * STUD_PITCH),
        )
        finger = b.snaps_of(hinge, HINGE, Polarity.STUD)[0]
        b.mate(
            "canopy_4x4",
            color,
            _index("canopy_4x4", HINGE, Polarity.ANTI_STUD),
            b.world_frame(hinge, finger),
            ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
        )
    b.fill(body.x1, body.x2, roof_k, roof_k + 1, z1 + screen.roof, body.z2, b.color_from(palette))
    return z1 + screen.top, roof_k + 1


def _rotor(b: _Builder, palette: Sequence[int], z1: int, z2: int, k: int) -> None:
    post = b.choose(range(z1, z2 - 1))
    tile = b.add(
        "tile_2x2_pin", b.color_from(palette), _pose(0.0, (k + 1) * PLATE_HEIGHT, (post + 1) * STUD_PITCH)
    )
    pin = b.snaps_of(tile, ROTOR_PIN, Polarity.STUD)[0]
    prop = b.mate(
        "propeller_4_blade",
        0,
        _index("propeller_4_blade", ROTOR_PIN, Polarity.ANTI_STUD),
        b.world_frame(tile, pin),
        ((1.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
    )
    blades = b.choose((2, 4))
    length = b.choose((4, 6, 8))
    color = b.color_from(palette)
    hub = b.scene[prop].pose[:3, 3]
    y = hub[1] + PLATE_HEIGHT
    reach = 10.0 + length * 10.0
    arms = [(-1.0, 0.0), (1.0, 0.0)] + ([(0.0, -1.0), (0.0, 1.0)] if blades == 4 else [])
    for dx, dz in arms:
        rotation = np.eye(3) if dz == 0 else rot_y(1)
        b.add(f"plate_1x{length}", color, _pose(hub[0] + dx * reach, y, hub[2] + dz * reach, rotation))


def _tail(b: _Builder, palette: Sequence[int], z2: int, k: int) -> None:
    fin = b.add(
        "tail_4x1x3", b.color_from(palette), _pose(-10.0, (k + 9) * PLATE_HEIGHT, (z2 - 1) * STUD_PITCH)
    )
    style = b.choose(("cutout", "cut", "jet"))
    color = b.color_from(palette)
    top = b.scene[fin].pose[1, 3]
    z = z2 * STUD_PITCH
    if style == "cutout":
        b.add("wing_3x4_cutout", color, _pose(0.0, top + PLATE_HEIGHT, z))
        return
    b.add("plate_2x4", color, _pose(0.0, top + PLATE_HEIGHT, z))
    y = top + 2 * PLATE_HEIGHT
    if style == "cut":
        b.add("plate_3x3_cut", color, _pose(-50.0, y, z + 10.0))
        b.add("plate_3x3_cut", color, _pose(50.0, y, z + 10.0, rot_y(3)))
    else:
        b.add("plate_1x2_jet", color, _pose(-30.0, y, z, rot_y(2)))
        b.add("plate_1x2_jet", color, _pose(30.0, y, z))


def _antenna(b: _Builder, palette: Sequence[int], z1: int, z2: int, k: int) -> None:
    row = b.choose(range(z1, z2))
    jumper = b.add(
        "plate_1x2_jumper",
        b.color_from(palette),
        _pose(0.0, (k + 1) * PLATE_HEIGHT, (row + 0.5) * STUD_PITCH),
    )
    stud = b.world_frame(jumper, _top_studs(b, jumper)[0])
    if b.choose((False, True), (0.6, 0.4)):
        b.mate("antenna_1x4", b.color_from(palette), _anti_stud("antenna_1x4"), stud)
    else:
        _doodads(b, [stud], tall=True)


def _roof(b: _Builder, cfg: VehicleConfig, palette: Sequence[int], body: _Body, z1: int, k: int) -> None:
    space = body.z2 - z1
    if space <= 0:
        options: tuple[str, ...] = ("none",)
        probs: tuple[float, ...] = (1.0,)
    elif space == 1:
        options, probs = ("none", "antenna"), (0.8, 0.2)
    elif space == 2:
        options, probs = ("none", "rotor", "antenna"), (0.6, 0.2, 0.2)
    else:
        options, probs = ("none", "rotor", "tail", "antenna"), (0.4, 0.2, 0.2, 0.2)
    if not cfg.rotor and "rotor" in options:
        keep = [i for i, o in enumerate(options) if o != "rotor"]
        options, probs = tuple(options[i] for i in keep), tuple(probs[i] for i in keep)
    ornament = b.choose(options, probs)
    with b.optional():
        if ornament == "rotor":
            _rotor(b, palette, z1, body.z2, k)
        elif ornament == "tail":
            _tail(b, palette, body.z2, k)
        elif ornament == "antenna":
            _antenna(b, palette, z1, body.z2, k)
    if (ornament == "none" or body.x2 - body.x1 == 4) and space > 0:
        if not b.choose((False, True), (1.0 - cfg.roof_stickouts, cfg.roof_stickouts)):
            return
        row = b.choose(range(z1, body.z2))
        y, z = k * PLATE_HEIGHT, (row + 0.5) * STUD_PITCH
        targets = [
            (_pose((body.x1 + 0.5) * STUD_PITCH, y, z), -1),
            (_pose((body.x2 - 0.5) * STUD_PITCH, y, z), 1),
        ]
        with b.optional():
            _stickouts(b, palette, targets)


def _vehicle(b: _Builder, cfg: VehicleConfig) -> None:
    count = b.choose((1, 2, 3, 4, 5), (0.05, 0.35, 0.35, 0.2, 0.05), color=True)
    palette = [b.choose(RCV_BODY_COLORS, color=True) for _ in range(count)]
    body, axles, tire = _chassis(b, cfg, palette)
    _fenders(b, cfg, palette, body, axles, tire)
    body_color = b.color_from(palette)
    if b.choose((False, True), (1.0 - cfg.lower_wings, cfg.lower_wings)):
        _lower_wings(b, palette, body, body_color)
        b.fill(body.x1, body.x2, body.top, body.top + 1, body.z1, body.z2, body_color)
        body.top += 1
    if b.choose((False, True), (1.0 - cfg.bumper, cfg.bumper)):
        _bumper(b, palette, body, body_color)
    height = b.choose((1, 3, 6, 9), cfg.body_heights)
    b.stack(body.x1, body.x2, body.top, body.top + height, body.z1, body.z2, body_color)
    body.top += height
    body.z1 += b.choose(range(body.z2 - body.z1 - 3))  # hood setback
    # The cabin (rear body) keeps the body colour or takes another palette colour: two-tone vehicles.
    cabin_color = body_color if b.choose((False, True), color=True) else b.color_from(palette)
    top_z1, roof_top = _windscreen(b, palette, body, cabin_color)
    _roof(b, cfg, palette, body, top_z1, roof_top)


def _finished(b: _Builder) -> Scene:
    """The built scene re-posed rigidly by the inverse of the chassis plate's pose (instance 1).

    The chassis plate then sits at the identity, where every dataset's first brick sits (and where a
    rebuild starts); since the plate lies along the construction frame's Z, this also turns the front
    to +X, like LTRON's output yaw. Lattice poses stay lattice poses: the move is a quarter-turn yaw
    and the chassis plate's own lattice offset.
    """
    chassis = b.scene[1].pose
    rotation = chassis[:3, :3].T
    move = transform(rotation, -rotation @ chassis[:3, 3])
    out = Scene()
    for inst in b.scene.instances():
        out.add(inst.shape, inst.color, move @ inst.pose, inst.id, check_collision=False)
    return out


def sample_vehicle_with_logprob(cfg: VehicleConfig, rng: np.random.Generator) -> tuple[Scene, float, float]:
    """One vehicle and the log2-probabilities (bits, <= 0) of its shape choices and its colour choices.

    Draws whole vehicles until one has min_bricks..max_bricks bricks; the log-probabilities are those of
    the accepted draw's choices (the renormalisation by the acceptance rate is not included).

    Raises:
        GenerationError: no valid vehicle within cfg.max_attempts draws.
    """
    for _ in range(cfg.max_attempts):
        b = _Builder(rng)
        try:
            _vehicle(b, cfg)
        except _Failed:
            continue
        if cfg.min_bricks <= len(b.scene) <= cfg.max_bricks:
            return _finished(b), b.shape_logp, b.color_logp
    raise GenerationError(f"no valid vehicle in {cfg.max_attempts} draws")


def sample_vehicle(cfg: VehicleConfig, rng: np.random.Generator) -> Scene:
    """One RC-Vehicles scene (see the module docstring); deterministic for a generator state."""
    return sample_vehicle_with_logprob(cfg, rng)[0]


def vehicle_entropy(cfg: VehicleConfig | None = None, samples: int = 200, seed: int = 0) -> dict[str, Any]:
    """Estimate the shape and colour entropy (bits) of the generator as mean -log2 p over samples.

    Also reports brick-count statistics and the generation time per vehicle.
    """
    cfg = cfg or VehicleConfig()
    rng = np.random.default_rng(seed)
    shape_bits, color_bits, bricks = [], [], []
    start = time.perf_counter()
    for _ in range(samples):
        scene, shape_logp, color_logp = sample_vehicle_with_logprob(cfg, rng)
        shape_bits.append(-shape_logp)
        color_bits.append(-color_logp)
        bricks.append(len(scene))
    seconds = time.perf_counter() - start
    s, c, n = np.array(shape_bits), np.array(color_bits), np.array(bricks)
    return {
        "samples": samples,
        "shape_bits": float(s.mean()),
        "shape_bits_stderr": float(s.std(ddof=1) / math.sqrt(samples)) if samples > 1 else 0.0,
        "color_bits": float(c.mean()),
        "color_bits_stderr": float(c.std(ddof=1) / math.sqrt(samples)) if samples > 1 else 0.0,
        "bricks_min": int(n.min()),
        "bricks_mean": float(n.mean()),
        "bricks_max": int(n.max()),
        "ms_per_vehicle": 1000.0 * seconds / samples,
    }
