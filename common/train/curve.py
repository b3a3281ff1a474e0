"""The learning-curve PNG of a run: loss and rollout scores against env frames, from log.jsonl."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only: no display here, and none wanted in a training process

import matplotlib.pyplot as plt  # noqa: E402


def plot_curve(log: str | Path, out: str | Path, title: str = "") -> None:
    """Two panels: training loss (total and per head), and the rollouts' F1b/F1a and share given up."""
    records = [
        json.loads(line) for line in Path(log).read_text(encoding="utf-8").splitlines() if line.strip()
    ]
    if not records:
        return
    frames = [r["frames"] for r in records]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    top.plot(frames, [r["loss"] for r in records], label="total", color="black", linewidth=2)
    for head in ("mode", "click", "release", "shape", "color", "rotation", "translation"):
        values = [r.get(f"loss/{head}") for r in records]
        if any(v for v in values):
            top.plot(frames, [v or 0.0 for v in values], label=head, linewidth=1)
    top.set_yscale("log")
    top.set_ylabel("training loss")
    top.legend(fontsize=7, ncol=4)
    for name in ("rollout_f1b", "rollout_f1a", "rollout_gave_up"):
        points = [(r["frames"], r[name]) for r in records if name in r]
        if points:
            bottom.plot(*zip(*points, strict=True), label=name.removeprefix("rollout_"), marker=".")
    bottom.set_ylim(0, 1.02)
    bottom.set_xlabel("env frames")
    bottom.set_ylabel("training rollouts (alpha mixture)")
    bottom.legend(fontsize=7)
    last = records[-1]
    fig.suptitle(
        f"{title}\n{last['frames']} frames, {last['samples']} samples, "
        f"{sum(r['epoch_seconds'] for r in records) / 60:.1f} min",
        fontsize=9,
    )
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)
