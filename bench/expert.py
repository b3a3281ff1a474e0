"""Milliseconds per expert label (rendering excluded) on RC-2, RC-8 and RC-V, during expert rollouts."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

from bench.common import parse_args, pin_cores, report
from common.data.registry import DATASETS
from common.env.break_and_make import BreakAndMakeEnv
from common.expert.expert import Expert
from common.rollout.episode import rollout
from common.rollout.policy import ExpertPolicy


def label_ms(dataset: str, episodes: int) -> float:
    """Median ms of Expert.label over every state of `episodes` expert rollouts (one process)."""
    env = BreakAndMakeEnv(dataset=dataset, split="test", max_steps=2048)
    expert = Expert()
    policy = ExpertPolicy()
    warm_up = 10**5 % env.scenes.count("test")
    rollout(env, policy, seed=warm_up, index=warm_up, expert=expert)  # caches and shader compile
    timings = [
        t for i in range(episodes) for t in rollout(env, policy, seed=i, index=i, expert=expert).label_seconds
    ]
    env.close()
    return 1000 * statistics.median(timings)


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv)
    print(f"expert: {pin_cores(args.cores)}")
    episodes = 5 if args.quick else 30
    print(
        f"expert: median ms per label over every state of {episodes} expert episodes per dataset, one process"
    )
    figures, units = {}, {}
    for dataset in ("rc-2", "rc-8", "rc-v"):
        if dataset not in DATASETS:
            print(f"  {dataset}: not registered, skipped")
            continue
        ms = label_ms(dataset, episodes)
        key = f"{dataset.replace('-', '')}_label_ms"
        figures[key], units[key] = round(ms, 3), "ms"
        print(f"  {dataset}: {ms:.3f} ms per label")
    report("expert", figures, units)


if __name__ == "__main__":
    main()
