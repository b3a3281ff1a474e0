"""The learning-curve PNG of a run: loss, held-out accuracy and rollout scores against env frames."""

from __future__ import annotations

import json
import os
import textwrap
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # files only: no display here, and none wanted in a training process

import matplotlib.pyplot as plt  # noqa: E402


def machine(device: Any) -> str:
    """The machine a run trains on, for a figure's title: the CPU's cores and torch threads, or the GPU."""
    import torch

    where = f"{os.cpu_count()} CPU cores, {torch.get_num_threads()} torch thread(s)"
    if getattr(device, "type", device) == "cuda":
        where = f"{torch.cuda.get_device_name(device)}, {where}"
    return where


def plot_curve(log: str | Path, out: str | Path, title: str = "") -> None:
    """Two panels: training loss (total and per head); held-out accuracy per head and rollout scores.

    `log` is a Trainer's log.jsonl (a line per epoch) or a learner's (a line per publication).
    """
    records = [
        json.loads(line) for line in Path(log).read_text(encoding="utf-8").splitlines() if line.strip()
    ]
    if not records:
        return
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    trained = [r for r in records if "loss" in r]  # a learner's first line is its initial weights
    top.plot(
        [r["frames"] for r in trained],
        [r["loss"] for r in trained],
        label="total",
        color="black",
        linewidth=2,
    )
    for head in ("mode", "click", "release", "shape", "color", "rotation", "translation"):
        points = [(r["frames"], r[f"loss/{head}"]) for r in trained if f"loss/{head}" in r]
        if points:
            top.plot(*zip(*points, strict=True), label=head, linewidth=1)
    top.set_yscale("log")
    top.set_ylabel("training loss")
    top.legend(fontsize=7, ncol=4)
    for head in ("mode", "color", "shape", "rotation", "click", "release"):
        points = [
            (r["frames"], r[f"heldout/accuracy/{head}"]) for r in records if f"heldout/accuracy/{head}" in r
        ]
        if points:
            bottom.plot(*zip(*points, strict=True), label=f"held-out {head}", linewidth=1)
    for name in ("rollout_f1b", "rollout_f1a", "rollout_gave_up"):
        points = [(r["frames"], r[name]) for r in records if name in r]
        if points:
            bottom.plot(*zip(*points, strict=True), label=name.replace("_", " "), marker=".")
    bottom.set_ylim(0, 1.02)
    bottom.set_xlabel("env frames")
    bottom.set_ylabel("held-out accuracy (test scenes);\ntraining rollouts (alpha mixture)", fontsize=8)
    bottom.legend(fontsize=7)
    last = records[-1]
    seconds = last["wall_seconds"] if "wall_seconds" in last else sum(r["epoch_seconds"] for r in records)
    lines = [
        *textwrap.wrap(title, 110),
        f"{last['frames']} frames, {last['samples']} samples, {seconds / 60:.1f} min",
    ]
    fig.suptitle("\n".join(lines), fontsize=9)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
