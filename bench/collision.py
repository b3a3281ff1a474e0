"""Collision and connection speed: static and motion-rule checks/s, and incremental connection updates.

Scenes: the 73-brick vehicle body (`bench.scenes.vehicle_scene`; the contract figures) and RC-8 scenes
from the RC sampler. One process, one thread; every figure is a median over repeats.

- static check: `CollisionWorld.static_hit(shape, pose, ignore=id)` for an instance's own shape at a
  random lattice pose near it (shifted by up to 2 studs / 3 plates, turned by a random quarter), so
  the queries mix hits and misses.
- motion check: `CollisionWorld.slide_hit(shape, pose, snap, ignore=id)` for random (instance, snap)
  pairs at their current poses (LTRON's slide-out rule used by remove, pick-and-place, rotate, ...).
- swept hull: `common.bricks.hull.convex_hull` of a catalog element and its copy moved along a random
  diagonal (what a slide off a non-box element builds), against `trimesh.convex.convex_hull` of the
  same points, per hull.
- connect update: `ConnectionIndex.move` of one instance after one edit (a lattice step of a stud or
  a plate, a lift, or a quarter turn; then the move back), per call; `Scene.move` (bounds, collision
  world and connections together) likewise.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.common import median_rate, parse_args, pin_cores, report, time_repeats
from bench.scenes import rc8_scenes, vehicle_scene
from common.bricks.catalog import all_shapes
from common.bricks.hull import convex_hull
from common.bricks.rotations import rot_y
from common.bricks.shape import BrickShape
from common.scene.scene import Scene

STATIC_TARGET = 50_000.0
MOTION_TARGET = 20_000.0
CONNECT_TARGET_MS = 0.2

StaticQuery = tuple[BrickShape, np.ndarray, int]
MotionQuery = tuple[BrickShape, np.ndarray, int, int]


def static_queries(scene: Scene, count: int, rng: np.random.Generator) -> list[StaticQuery]:
    """Instances' own shapes at random lattice poses near them, turned a random quarter about +y."""
    insts = scene.instances()
    out = []
    for _ in range(count):
        inst = insts[int(rng.integers(len(insts)))]
        pose = inst.pose.copy()
        pose[:3, :3] = rot_y(int(rng.integers(4))) @ pose[:3, :3]
        pose[0, 3] += 20.0 * int(rng.integers(-2, 3))
        pose[1, 3] += 8.0 * int(rng.integers(-3, 4))
        pose[2, 3] += 20.0 * int(rng.integers(-2, 3))
        out.append((inst.shape, pose, inst.id))
    return out


def motion_queries(scene: Scene, count: int, rng: np.random.Generator) -> list[MotionQuery]:
    """Random (instance, snap) pairs at the instances' current poses."""
    insts = scene.instances()
    out = []
    for _ in range(count):
        inst = insts[int(rng.integers(len(insts)))]
        out.append((inst.shape, inst.pose, int(rng.integers(len(inst.shape.snaps))), inst.id))
    return out


def run_static(scene: Scene, queries: Sequence[StaticQuery]) -> int:
    """Run the queries; the number of hits."""
    hit = scene.collision.static_hit
    return sum(hit(shape, pose, ignore) is not None for shape, pose, ignore in queries)


def run_motion(scene: Scene, queries: Sequence[MotionQuery]) -> int:
    """Run the queries; the number of blocked slides."""
    slide = scene.collision.slide_hit
    return sum(slide(shape, pose, snap, ignore) is not None for shape, pose, snap, ignore in queries)


@dataclass(frozen=True)
class Rates:
    """Checks per second over a query mix, and over its free (miss) part alone."""

    static: float
    motion: float
    static_hit_fraction: float
    motion_blocked_fraction: float
    static_misses_only: float
    motion_free_only: float


def check_rates(scenes: Sequence[Scene], count: int, repeats: int, rng: np.random.Generator) -> Rates:
    """Static and motion checks/s over `count` queries spread across the scenes."""
    per_scene = max(1, count // len(scenes))
    static = [(s, static_queries(s, per_scene, rng)) for s in scenes]
    motion = [(s, motion_queries(s, per_scene, rng)) for s in scenes]
    # Warm-up: fills the per-shape / per-(shape, snap) geometry caches (convex hulls are built once).
    hits = sum(run_static(s, q) for s, q in static)
    blocked = sum(run_motion(s, q) for s, q in motion)
    total = per_scene * len(scenes)
    # The free queries alone: a miss must test every element against everything near it (the slow case).
    static_free = [
        (s, [q for q in qs if s.collision.static_hit(q[0], q[1], q[2]) is None]) for s, qs in static
    ]
    motion_free = [(s, [q for q in qs if s.collision.slide_hit(*q) is None]) for s, qs in motion]

    def rate(batches: Sequence[tuple[Scene, Sequence[Any]]], run: Callable[[Scene, Any], int]) -> float:
        n = sum(len(q) for _, q in batches)
        if n == 0:
            return float("nan")

        def once(_: int) -> None:
            for s, q in batches:
                run(s, q)

        return median_rate(once, n, repeats)

    return Rates(
        static=rate(static, run_static),
        motion=rate(motion, run_motion),
        static_hit_fraction=hits / total,
        motion_blocked_fraction=blocked / total,
        static_misses_only=rate(static_free, run_static),
        motion_free_only=rate(motion_free, run_motion),
    )


def update_times(scene: Scene, edits: int, rng: np.random.Generator) -> tuple[list[float], list[float]]:
    """Seconds per ConnectionIndex.move and per Scene.move, each measured after one edit of the pose."""
    steps = [np.array(v, dtype=np.float64) for v in ((20, 0, 0), (-20, 0, 0), (0, 0, 20), (0, 0, -20))]
    steps += [np.array([0.0, 8.0, 0.0]), np.array([0.0, 48.0, 0.0])]
    ids = [inst.id for inst in scene]
    connect, move = [], []
    clock = time.perf_counter
    for _ in range(edits):
        iid = ids[int(rng.integers(len(ids)))]
        inst = scene[iid]
        home = inst.pose.copy()
        away = home.copy()
        step = int(rng.integers(len(steps) + 1))
        if step == len(steps):  # a rotate edit: a quarter turn in place
            away[:3, :3] = rot_y(1) @ away[:3, :3]
        else:
            away[:3, 3] += steps[step]
        for pose in (away, home):
            start = clock()
            scene.connections.move(iid, inst.shape, pose)
            connect.append(clock() - start)
        for pose in (away, home):
            start = clock()
            scene.move(iid, pose)
            move.append(clock() - start)
    return connect, move


def hull_ms(repeats: int, rng: np.random.Generator) -> tuple[float, float]:
    """Median ms per swept hull over every catalog element: (convex_hull, trimesh's)."""
    import trimesh

    point_sets = []
    for element in (e for shape in all_shapes() for e in shape.collision):
        direction = rng.normal(size=3)
        point_sets.append(np.concatenate([element.vertices, element.vertices + direction * 10.0]))

    def per_hull(hull: Callable[[np.ndarray], object]) -> float:
        def once(_: int) -> None:
            for points in point_sets:
                hull(points)

        return statistics.median(time_repeats(once, repeats)) * 1e3 / len(point_sets)

    return per_hull(convex_hull), per_hull(trimesh.convex.convex_hull)


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv)
    print(f"collision: {pin_cores(args.cores)}")
    count, repeats, edits, n_rc = (3000, 3, 1500, 4) if args.quick else (20000, 7, 10000, 16)
    rng = np.random.default_rng(0)
    vehicle = vehicle_scene()
    rc8 = rc8_scenes(n_rc, seed=0)
    print(
        f"collision: one process; medians over {repeats} repeats of {count} checks; "
        f"vehicle scene {len(vehicle)} bricks / {len(vehicle.edges()) // 2} connections; {n_rc} RC-8 scenes"
    )
    v = check_rates([vehicle], count, repeats, rng)
    r = check_rates(rc8, count, repeats, rng)
    for label, rates in (("vehicle", v), ("RC-8", r)):
        print(
            f"  {label} static_hit: {rates.static:,.0f} checks/s (hits {rates.static_hit_fraction:.0%}; "
            f"misses alone {rates.static_misses_only:,.0f}/s)"
        )
        print(
            f"  {label} slide_hit:  {rates.motion:,.0f} checks/s "
            f"(blocked {rates.motion_blocked_fraction:.0%}; free alone {rates.motion_free_only:,.0f}/s)"
        )
    v_static, v_motion = v.static, v.motion
    ours_ms, trimesh_ms = hull_ms(repeats, rng)
    print(f"  swept hull: {ours_ms:.3f} ms (trimesh.convex.convex_hull: {trimesh_ms:.3f} ms)")

    work = vehicle.copy()
    before = work.edges()
    update_times(work, 200, rng)  # warm-up
    connect, move = update_times(work, edits, rng)
    if work.edges() != before:
        raise AssertionError("connection updates did not restore the scene's edges")
    connect_ms = statistics.median(connect) * 1e3
    move_ms = statistics.median(move) * 1e3
    p90 = float(np.percentile(connect, 90)) * 1e3
    print(
        f"  ConnectionIndex.move after one edit: median {connect_ms:.4f} ms, p90 {p90:.4f} ms "
        f"over {len(connect)} updates (target <= {CONNECT_TARGET_MS} ms)"
    )
    print(f"  Scene.move after one edit:           median {move_ms:.4f} ms")
    missed = [
        name
        for name, ok in (
            ("static_checks_per_s", v_static >= STATIC_TARGET),
            ("motion_checks_per_s", v_motion >= MOTION_TARGET),
            ("connect_update_ms", connect_ms <= CONNECT_TARGET_MS),
        )
        if not ok
    ]
    print(f"  targets: {'all met' if not missed else 'missed ' + ', '.join(missed)}")
    figures = {
        "static_checks_per_s": round(v_static, 1),
        "motion_checks_per_s": round(v_motion, 1),
        "connect_update_ms": round(connect_ms, 5),
        "rc8_static_checks_per_s": round(r.static, 1),
        "rc8_motion_checks_per_s": round(r.motion, 1),
        "scene_move_ms": round(move_ms, 5),
        "swept_hull_ms": round(ours_ms, 4),
        "trimesh_swept_hull_ms": round(trimesh_ms, 4),
    }
    units = {
        "static_checks_per_s": "checks/s",
        "motion_checks_per_s": "checks/s",
        "connect_update_ms": "ms",
        "rc8_static_checks_per_s": "checks/s",
        "rc8_motion_checks_per_s": "checks/s",
        "scene_move_ms": "ms",
        "swept_hull_ms": "ms per hull",
        "trimesh_swept_hull_ms": "ms per hull",
    }
    report("collision", figures, units)


if __name__ == "__main__":
    main()
