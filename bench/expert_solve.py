"""How often the expert alone solves test scenes (F1a = 1, AED = 0), and how it recovers from random steps."""

from __future__ import annotations

import argparse
import multiprocessing
import statistics
from collections.abc import Sequence
from functools import partial

from bench.common import parse_args, report
from common.data.registry import DATASETS
from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import Episode, rollout
from common.rollout.policy import ExpertPolicy, Mixture, Policy, RandomPolicy

FULL = {"rc-2": 1000, "rc-4": 1000, "rc-8": 1000, "rc-v": 200}
QUICK = {"rc-2": 6, "rc-4": 6, "rc-8": 4, "rc-v": 2}
"""--quick: a smoke run that every figure comes out of (the test suite runs it), not a measurement."""
RANDOM_SHARE = 0.25


def _run(dataset: str, random_share: float, indices: Sequence[int]) -> list[Episode]:
    env = BreakAndMakeEnv(dataset=dataset, split="test", max_steps=2048 if dataset == "rc-v" else 512)
    policy: Policy = ExpertPolicy()
    if random_share:
        policy = Mixture(1.0 - random_share, RandomPolicy(env.action_space))
    try:
        return [rollout(env, policy, seed=i, index=i) for i in indices]
    finally:
        env.close()


def run(dataset: str, episodes: int, random_share: float, workers: int) -> list[Episode]:
    """Episodes on test scenes 0..episodes-1, split over worker processes (results are per scene)."""
    chunks = [list(range(w, episodes, workers)) for w in range(workers)]
    if workers == 1:
        return _run(dataset, random_share, chunks[0])
    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        parts = pool.map(partial(_run, dataset, random_share), chunks)
    return [episode for part in parts for episode in part]


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""

    def extra(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--workers", type=int, default=2, help="processes (results do not depend on it)")

    args = parse_args(__doc__ or "", argv, extra)
    sizes = QUICK if args.quick else FULL
    figures: dict[str, float] = {}
    units: dict[str, str] = {}
    print(f"expert_solve: test scenes, the expert alone; recovery with {RANDOM_SHARE:.0%} random steps")
    for dataset, episodes in sizes.items():
        if dataset not in DATASETS:
            print(f"  {dataset}: not registered, skipped")
            continue
        key = dataset.replace("-", "")
        done = run(dataset, episodes, 0.0, args.workers)
        success = sum(e.solved for e in done) / len(done)
        steps = statistics.mean(e.steps for e in done if e.solved) if any(e.solved for e in done) else 0.0
        figures[f"{key}_success"], units[f"{key}_success"] = round(success, 4), "fraction"
        figures[f"{key}_mean_steps"], units[f"{key}_mean_steps"] = round(steps, 1), "steps"
        lengths = sorted(e.steps for e in done)
        solved_count, gave_up_count = sum(e.solved for e in done), sum(e.gave_up for e in done)
        print(
            f"  {dataset}: solved {solved_count}/{len(done)} ({success:.1%}); steps of solved episodes: mean "
            f"{steps:.1f}; all episodes: min {lengths[0]}, max {lengths[-1]}; gave up {gave_up_count}"
        )
        if dataset in ("rc-4", "rc-8"):
            noisy = run(dataset, episodes, RANDOM_SHARE, args.workers)
            solved = sum(e.solved for e in noisy) / len(noisy)
            gave_up = sum(e.gave_up for e in noisy) / len(noisy)
            figures[f"{key}_random25_success"], units[f"{key}_random25_success"] = (
                round(solved, 4),
                "fraction",
            )
            figures[f"{key}_random25_gave_up"], units[f"{key}_random25_gave_up"] = (
                round(gave_up, 4),
                "fraction",
            )
            print(f"  {dataset}, {RANDOM_SHARE:.0%} random steps: solved {solved:.1%}, gave up {gave_up:.1%}")
    report("expert_solve", figures, units)


if __name__ == "__main__":
    main()
