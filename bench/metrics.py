"""Milliseconds per full metric set (F1b, F1e, F1a, AED) on RC-V assemblies against perturbed copies."""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence

import numpy as np

from bench.common import parse_args, pin_cores, report
from common.bricks.rotations import rot_y, transform
from common.data.registry import generate_scene, generator_for
from common.metrics.scores import score
from common.scene.assembly import Assembly


def perturbed(target: Assembly, rng: np.random.Generator) -> list[Assembly]:
    """Predictions a learner might produce: moved whole, bricks missing, bricks displaced, recoloured."""
    ids = target.instance_ids
    moved = transform(rot_y(int(rng.integers(4))), rng.integers(-5, 5, 3) * 20.0)
    out = [Assembly(target.shape, target.color, np.einsum("ij,njk->nik", moved, target.pose), target.edges)]
    missing = target.shape.copy()
    missing[rng.choice(ids, size=max(1, len(ids) // 5), replace=False)] = 0
    out.append(
        Assembly(
            missing,
            target.color,
            target.pose,
            target.edges[:, np.isin(target.edges[0], np.flatnonzero(missing))],
        )
    )
    displaced = target.pose.copy()
    for i in rng.choice(ids, size=max(1, len(ids) // 4), replace=False):
        displaced[i, :3, 3] += rng.integers(-3, 4, 3) * np.array([20.0, 8.0, 20.0])
    out.append(Assembly(target.shape, target.color, displaced, target.edges))
    recoloured = target.color.copy()
    recoloured[rng.choice(ids, size=max(1, len(ids) // 5), replace=False)] = 15
    out.append(Assembly(target.shape, recoloured, target.pose, target.edges))
    return out


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv)
    print(f"metrics: {pin_cores(args.cores)}")
    scenes = 5 if args.quick else 40
    gen = generator_for("rc-v")
    targets = [generate_scene(gen, 0, "test", i).assembly() for i in range(scenes)]
    rng = np.random.default_rng(0)
    cases = [(p, t) for t in targets for p in perturbed(t, rng)]
    score(*cases[0])  # warm-up: catalog and symmetry tables
    times = []
    for pred, target in cases:
        start = time.perf_counter()
        score(pred, target)
        times.append(time.perf_counter() - start)
    ms = 1000 * statistics.median(times)
    sizes = [len(t) for t in targets]
    print(
        f"metrics: {len(cases)} (prediction, target) pairs from {scenes} RC-V test vehicles "
        f"({min(sizes)}-{max(sizes)} bricks)"
    )
    print(f"  full metric set: median {ms:.2f} ms, p90 {1000 * float(np.quantile(times, 0.9)):.2f} ms")
    report("metrics", {"rcv_metrics_ms": round(ms, 3)}, {"rcv_metrics_ms": "ms"})


if __name__ == "__main__":
    main()
