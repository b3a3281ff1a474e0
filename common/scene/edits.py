"""Edit operations over a Scene: each validates fully, then changes the scene only on success.

Every op takes `commit`: with commit=False it is a dry run that returns what would happen (the
EditResult, with the resulting pose) and leaves the scene untouched; the expert plans this way.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from common.bricks.rotations import inverse_rigid, rot_y, rotation_index, transform
from common.bricks.shape import BrickShape
from common.scene.scene import WORLD_LIMIT, Scene, world_bounds

TRANSLATE_DISTANCES: tuple[float, ...] = (8.0, 20.0, 24.0, 48.0, 80.0)
"""LDU offsets of the translate action (plate, stud, brick and multiples), each in both directions."""
LIFT_STEP = 24.0
"""LDU step used to lift a floating brick until it clears the scene."""
FLOAT_OFFSET = 48.0
"""LDU gap between a floating brick and the top of the scene."""


@dataclass(frozen=True)
class EditResult:
    """Outcome of an edit: ok, or a machine-readable code and a human reason. Truthy when ok."""

    ok: bool
    code: str = "ok"
    reason: str = ""
    instance: int | None = None
    """The instance the edit created, moved or removed (on success; None for an uncommitted insert)."""
    pose: np.ndarray | None = field(default=None, compare=False)
    """The pose the brick ends up in (on success); what a dry run (commit=False) would produce."""

    def __bool__(self) -> bool:
        return self.ok


def _fail(code: str, reason: str) -> EditResult:
    return EditResult(False, code, reason)


def _first_failure(*checks: Callable[[], EditResult | None]) -> EditResult | None:
    """The result of the first failing check (run lazily, in order), or None when all pass.

    A failed EditResult is falsy, so `check_a() or check_b()` would skip past failures: test for None.
    """
    for check in checks:
        bad = check()
        if bad is not None:
            return bad
    return None


def _check_snap(scene: Scene, instance: int, snap: int) -> EditResult | None:
    if instance not in scene:
        return _fail("no_instance", f"no brick with id {instance}")
    shape = scene[instance].shape
    if not 0 <= snap < len(shape.snaps):
        return _fail("bad_snap", f"snap {snap} out of range for {shape.name} ({len(shape.snaps)} snaps)")
    return None


def _check_free(scene: Scene, instance: int, snap: int, pose: np.ndarray, where: str) -> EditResult | None:
    """Motion rule: the brick must be able to slide off along the snap's axis."""
    inst = scene[instance]
    blocker = scene.collision.slide_hit(inst.shape, pose, snap, ignore=instance)
    if blocker is not None:
        reason = f"brick {instance} cannot slide out along snap {snap}{where}: brick {blocker} is in the way"
        return _fail("blocked", reason)
    return None


def _check_inside(shape: BrickShape, pose: np.ndarray) -> EditResult | None:
    if np.abs(world_bounds(shape, pose)).max() > WORLD_LIMIT:
        return _fail(
            "out_of_world", f"{shape.name} would leave the world (|x|, |y|, |z| <= {WORLD_LIMIT:g} LDU)"
        )
    return None


def float_above(scene: Scene, shape: BrickShape, pose: np.ndarray, exclude: int | None = None) -> np.ndarray:
    """Lift a pose in LIFT_STEP steps (at least one) until the shape clears the scene, plus FLOAT_OFFSET."""
    box = scene.bounds(exclude=exclude)
    out = pose.copy()
    if box is None:
        return out
    top = box[1, 1]
    out[1, 3] += LIFT_STEP
    while world_bounds(shape, out)[0, 1] <= top:
        out[1, 3] += LIFT_STEP
    out[1, 3] += FLOAT_OFFSET
    return out


def insert(scene: Scene, shape: BrickShape, color: int, commit: bool = True) -> EditResult:
    """Add a brick upright: at the origin in an empty scene, else floating above the assembly.

    As in LTRON, the first vertical snap is moved onto the origin (x = z = 0 above the scene) before
    lifting, so inserted bricks line up with the lattice of the first brick.
    """
    pose = np.eye(4)
    if len(scene):
        vertical = np.flatnonzero(np.abs(shape.snap_axes[:, 1]) > 0.999)
        if len(vertical):
            pose[:3, 3] = -shape.snap_positions[vertical[0]]
        pose = float_above(scene, shape, pose)
    bad = _check_inside(shape, pose)
    if bad is not None:
        return bad
    hit = scene.collision.static_hit(shape, pose)
    if hit is not None:
        return _fail("collision", f"inserted {shape.name} would collide with brick {hit}")
    if not commit:
        return EditResult(True, pose=pose)
    return EditResult(True, instance=scene.add(shape, color, pose, check_collision=False), pose=pose)


def remove(scene: Scene, instance: int, snap: int, commit: bool = True) -> EditResult:
    """Remove a brick if it can slide off along the clicked snap (LTRON's motion rule)."""
    bad = _first_failure(
        lambda: _check_snap(scene, instance, snap),
        lambda: _check_free(scene, instance, snap, scene[instance].pose, ""),
    )
    if bad is not None:
        return bad
    if commit:
        scene.remove(instance)
    return EditResult(True, instance=instance)


def place_candidates(
    scene: Scene, pick: tuple[int, int], place: tuple[int, int]
) -> list[np.ndarray] | EditResult:
    """Poses that mate the pick snap with the place snap, 4 rolls ordered closest-orientation first."""
    (pi, ps), (qi, qs) = pick, place
    bad = _first_failure(lambda: _check_snap(scene, pi, ps), lambda: _check_snap(scene, qi, qs))
    if bad is not None:
        return bad
    if pi == qi:
        return _fail("self", "cannot attach a brick to itself")
    moving, target = scene[pi], scene[qi]
    a, b = moving.shape.snaps[ps], target.shape.snaps[qs]
    if a.kind != b.kind or a.polarity == b.polarity:
        return _fail(
            "incompatible",
            f"snap {ps} ({a.kind}{a.polarity:+d}) cannot mate snap {qs} ({b.kind}{b.polarity:+d})",
        )
    return mating_poses(moving.shape, ps, target.pose @ b.frame, moving.pose)


def mating_poses(
    shape: BrickShape, snap: int, target_frame: np.ndarray, current: np.ndarray
) -> list[np.ndarray]:
    """The 4 poses putting a snap onto a world frame (k * 90 degree rolls), closest to current first."""
    poses = list(target_frame @ _rolled_inverses(shape, snap))
    # Closeness of orientation = trace(R_current^T R), the sum of the elementwise product; the stable
    # sort keeps roll order on ties.
    return sorted(poses, key=lambda p: -float((current[:3, :3] * p[:3, :3]).sum()))


@functools.lru_cache(maxsize=65536)
def _rolled_inverses(shape: BrickShape, snap: int) -> np.ndarray:
    """(4, 4, 4): roll k about the snap's axis, then the inverse of the snap's frame, per k."""
    local_inv = inverse_rigid(shape.snaps[snap].frame)
    found = np.stack([transform(rot_y(k)) @ local_inv for k in range(4)])
    found.flags.writeable = False  # shared by every caller
    return found


def pick_and_place(
    scene: Scene, pick: tuple[int, int], place: tuple[int, int] | None, commit: bool = True
) -> EditResult:
    """Move a brick so its pick snap mates the place snap; place=None lifts it above the scene.

    The brick must be free to slide off its pick snap where it is, and free to slide in along the
    same snap at the destination; the first collision-free of the 4 rolls wins.
    """
    pi, ps = pick
    bad = _check_snap(scene, pi, ps)
    if bad is not None:
        return bad
    inst = scene[pi]
    bad = _check_free(scene, pi, ps, inst.pose, " from its position")
    if bad is not None:
        return bad
    if place is None:
        pose = float_above(scene, inst.shape, inst.pose, exclude=pi)
        bad = _check_inside(inst.shape, pose)
        if bad is not None:
            return bad
        return _commit_move(scene, pi, pose, commit)
    candidates = place_candidates(scene, pick, place)
    if isinstance(candidates, EditResult):
        return candidates
    last = None
    for pose in candidates:
        last = _check_inside(inst.shape, pose)
        if last is None:
            last = _check_free(scene, pi, ps, pose, " at the destination")
        if last is None:
            return _commit_move(scene, pi, pose, commit)
    assert last is not None
    return _fail(last.code, f"no collision-free roll: {last.reason}")


def _commit_move(scene: Scene, instance: int, pose: np.ndarray, commit: bool) -> EditResult:
    if commit:
        scene.move(instance, pose)
    return EditResult(True, instance=instance, pose=pose)


def _move_checked(scene: Scene, instance: int, snap: int, pose: np.ndarray, commit: bool) -> EditResult:
    inst = scene[instance]
    bad = _first_failure(
        lambda: _check_free(scene, instance, snap, inst.pose, " before moving"),
        lambda: _check_inside(inst.shape, pose),
        lambda: _check_free(scene, instance, snap, pose, " at the destination"),
    )
    if bad is not None:
        return bad
    return _commit_move(scene, instance, pose, commit)


def rotate(
    scene: Scene,
    instance: int,
    snap: int,
    rotation: np.ndarray,
    frame: np.ndarray | None = None,
    commit: bool = True,
) -> EditResult:
    """Rotate a brick about its clicked snap by an axis-aligned rotation.

    Args:
        rotation: 3x3 rotation, one of the 24 axis-aligned ones, expressed in `frame`.
        frame: 3x3 world orientation of the rotation's axes, pivoting at the snap (default: the
            snap's own frame). The env passes the camera-aligned frame here.
    """
    bad = _check_snap(scene, instance, snap)
    if bad is not None:
        return bad
    try:
        rotation_index(np.asarray(rotation, dtype=np.float64))
    except ValueError as exc:
        return _fail("bad_argument", str(exc))
    inst = scene[instance]
    snap_world = inst.pose @ inst.shape.snaps[snap].frame
    pivot = transform(snap_world[:3, :3] if frame is None else frame, snap_world[:3, 3])
    pose = pivot @ transform(rotation) @ inverse_rigid(pivot) @ inst.pose
    return _move_checked(scene, instance, snap, _snap_to_lattice(pose), commit)


def translate(
    scene: Scene,
    instance: int,
    snap: int,
    axis: int,
    distance: float,
    frame: np.ndarray | None = None,
    commit: bool = True,
) -> EditResult:
    """Translate a brick by one of the discrete distances (signed) along axis 0, 1 or 2 of a frame.

    Args:
        frame: 3x3 world orientation whose columns are the axes (default: world axes).
    """
    bad = _check_snap(scene, instance, snap)
    if bad is not None:
        return bad
    if isinstance(axis, bool) or axis not in (0, 1, 2):
        return _fail("bad_argument", f"axis must be 0, 1 or 2, got {axis}")
    if abs(float(distance)) not in TRANSLATE_DISTANCES:
        return _fail("bad_argument", f"distance {distance} not in +-{TRANSLATE_DISTANCES}")
    axes = np.eye(3) if frame is None else np.asarray(frame, dtype=np.float64)
    pose = scene[instance].pose.copy()
    pose[:3, 3] += axes[:, axis] * float(distance)
    return _move_checked(scene, instance, snap, pose, commit)


def _snap_to_lattice(pose: np.ndarray) -> np.ndarray:
    # Pivoting about a snap adds float dust (1e-15) to exact lattice poses; snap entries that are
    # within 1e-9 of a round value back onto it so equality and hashing stay exact.
    out = pose.copy()
    rounded = np.round(out, 6)
    close = np.abs(out - rounded) < 1e-9
    out[close] = rounded[close]
    return out
