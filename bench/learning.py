"""Learning, measured: `train --preset P --minutes M` here, then the policy alone, sampled, on test scenes.

The paper's protocol for the table (policy alone, heads sampled, test scenes 0..N-1, episode i seeded
with i), after a wall-clock budget of one-process training; the held-out probe's last per-head
accuracies come from the run's log.jsonl, and a final probe 8x larger (`--final-states`, the first
states of the same test scenes) measures the trained model once more, with Wilson intervals. Run it in
the background: the full run takes M minutes plus the evaluation (`--quick`: a quarter minute of short
epochs and 3 episodes, for the test suite, under the same names: `*_train_minutes` says what was
trained).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from bench.common import parse_args, report
from common.policy.act import LearnedPolicy
from common.policy.network import HEADS
from common.train.config import train_preset
from common.train.evaluate import endings, evaluate, intervals, table
from common.train.loop import Trainer
from common.train.probe import HeldOutProbe, head_intervals

QUICK = {"steps_per_epoch": 64, "samples_per_epoch": 256, "heldout_states": 64}
"""What --quick changes in the preset besides the budget."""


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="rc2-cpu", help="training preset (default rc2-cpu)")
    parser.add_argument("--minutes", type=float, default=60.0, help="training wall-clock budget (default 60)")
    parser.add_argument("--episodes", type=int, default=100, help="test episodes (default 100: scenes 0-99)")
    parser.add_argument(
        "--out", type=Path, default=None, help="run folder (default runs/bench-learning-PRESET)"
    )
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: the cores the load leaves free)"
    )
    parser.add_argument(
        "--final-states",
        type=int,
        default=2048,
        help="expert states of test scenes in the final held-out probe (default 2048; --quick: 64)",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=JSON",
        help="replace a TrainConfig field (repeatable), e.g. "
        "--set 'policy_overrides={\"patch_norm\": false}'",
    )


def free_cores() -> int:
    """Cores not taken by the load of the last minute (at least one): what training may use."""
    cores = os.cpu_count() or 1
    return max(1, cores - round(os.getloadavg()[0]))


def main(argv: Sequence[str] | None = None) -> None:
    """Train, evaluate, print the figures and the JSON line."""
    args = parse_args(__doc__ or "", argv, _arguments)
    minutes, episodes = (0.25, 3) if args.quick else (args.minutes, args.episodes)
    threads = args.threads or free_cores()
    torch.set_num_threads(threads)
    out = args.out or Path("runs") / f"bench-learning-{args.preset}{'-quick' if args.quick else ''}"
    # --quick: short epochs and a small probe, so that the run fits the test suite (same figure names).
    changes = {field: json.loads(value) for field, value in (item.split("=", 1) for item in args.set)}
    config = train_preset(args.preset, **(QUICK if args.quick else {}), **changes)
    print(
        f"learning: {args.preset} {changes or ''}, {minutes:g} min, {threads} torch thread(s) of "
        f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}"
    )
    start = time.monotonic()
    trainer = Trainer(config, out, preset=args.preset)
    try:
        trainer.run(minutes=minutes, progress=False)
    finally:
        trainer.close()
    trained = time.monotonic() - start
    last = json.loads((out / "log.jsonl").read_text().splitlines()[-1])
    policy = LearnedPolicy(trainer.model, sample=True, version=trainer.policy.version)
    results = evaluate(policy, dataset=config.dataset, episodes=episodes, env_options=config.env)
    row = {**table(results), **endings(results)}
    prefix = f"{args.preset.replace('-', '_')}_{round(args.minutes)}min"
    figures: dict[str, float] = {
        f"{prefix}_f1a": row["f1a"],
        f"{prefix}_f1b": row["f1b"],
        f"{prefix}_f1e": row["f1e"],
        f"{prefix}_aed": row["aed"],
        f"{prefix}_frames": float(last["frames"]),
        f"{prefix}_samples": float(last["samples"]),
        f"{prefix}_train_minutes": round(trained / 60, 2),
        f"{prefix}_ended_by_agent": float(row["ended_by_agent"]),
        f"{prefix}_truncated": float(row["truncated"]),
        "threads": float(threads),
    }
    if trainer.core.lr_cut_frames is not None:  # where the cut fell (placed in time under a budget)
        figures[f"{prefix}_lr_cut_frames"] = float(trainer.core.lr_cut_frames)
    for name, (low, high) in intervals(results).items():
        figures[f"{prefix}_{name}_low"], figures[f"{prefix}_{name}_high"] = low, high
    for head in HEADS:
        if f"heldout/accuracy/{head}" in last:
            figures[f"{prefix}_heldout_{head}"] = round(last[f"heldout/accuracy/{head}"], 4)
    # The run's probe is small (its 256 states hold about 47 inserts on RC-2: one state is 0.02 of
    # colour); the final one is 8x larger and says its interval.
    final = HeldOutProbe(config, 64 if args.quick else args.final_states).measure(trainer.model)
    figures[f"{prefix}_final_heldout_states"] = float(final["heldout/rows/mode"])
    for head, measured in head_intervals(final).items():
        figures[f"{prefix}_final_heldout_{head}"] = round(measured["accuracy"], 4)
        for name in ("ci95_low", "ci95_high", "rows"):
            figures[f"{prefix}_final_heldout_{head}_{name}"] = round(measured[name], 4)
    units = {name: "" for name in figures}
    units |= {
        f"{prefix}_frames": "env steps",
        f"{prefix}_samples": "samples",
        f"{prefix}_train_minutes": "min",
        f"{prefix}_final_heldout_states": "states",
    }
    units |= {name: "states" for name in figures if name.endswith("_rows")}
    units |= {name: "env steps" for name in figures if name.endswith("_lr_cut_frames")}
    for name, value in figures.items():
        print(f"  {name}: {value}")
    report("learning", figures, units)


if __name__ == "__main__":
    main()
