"""Metric speed: a full metric set on RC-V against perturbed copies (ms); scoring a 5,000-brick file (s)."""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from bench.common import parse_args, pin_cores, report
from common.bricks.catalog import shape_by_id
from common.bricks.rotations import rot_y, transform
from common.data.registry import generate_scene, generator_for
from common.metrics.scores import score
from common.scene.assembly import Assembly
from common.scene.ldraw import format_ldraw, read_assembly

LARGE_MODEL = 5000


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


def large_model_files(targets: list[Assembly], folder: Path) -> tuple[Path, Path]:
    """A LARGE_MODEL-brick target (the vehicles side by side, repeated) and a moved copy missing 10%."""
    parts: list[tuple[str, int, np.ndarray]] = []
    for copy in range(LARGE_MODEL):
        if len(parts) >= LARGE_MODEL:
            break
        target = targets[copy % len(targets)]
        offset = transform(translation=np.array([400.0 * (copy % 12), 0.0, 400.0 * (copy // 12)]))
        parts += [
            (shape_by_id(int(target.shape[i])).ldraw_part, int(target.color[i]), offset @ target.pose[i])
            for i in target.instance_ids.tolist()
        ]
    parts = parts[:LARGE_MODEL]
    keep = np.random.default_rng(1).random(len(parts)) > 0.1
    moved = transform(rot_y(1), np.array([40.0, 8.0, -20.0]))
    pred = [(part, color, moved @ pose) for (part, color, pose), k in zip(parts, keep, strict=True) if k]
    (folder / "target.ldr").write_text(format_ldraw(parts, kind="ldr"))
    (folder / "pred.ldr").write_text(format_ldraw(pred, kind="ldr"))
    return folder / "pred.ldr", folder / "target.ldr"


def score_files(pred: Path, target: Path) -> float:
    """Seconds for what `instructionet score` does: read both files and compute the four metrics."""
    start = time.perf_counter()
    score(read_assembly(pred), read_assembly(target))
    return time.perf_counter() - start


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
    with tempfile.TemporaryDirectory() as folder:
        large = large_model_files(targets, Path(folder))
        large_s = min(score_files(*large) for _ in range(1 if args.quick else 3))
    print(f"  {LARGE_MODEL}-brick model file against a moved copy missing 10%: {large_s:.2f} s")
    report(
        "metrics",
        {"rcv_metrics_ms": round(ms, 3), "score_5000_s": round(large_s, 3)},
        {"rcv_metrics_ms": "ms", "score_5000_s": "s"},
    )


if __name__ == "__main__":
    main()
