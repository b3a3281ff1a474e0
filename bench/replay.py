"""Replay service core: durable inserts/s, sample64 latency and bytes per transition on RC-8 and RC-V.

In the same run, the same RC-8 transitions through the peer a PyTorch user would pick: torchrl's
ReplayBuffer with LazyTensorStorage (in memory) and LazyMemmapStorage (memory-mapped files in a
temporary folder, not fsynced), holding raw tensors (image, instruction image, label fields, bool
masks). torchrl is optional (`make bench-deps`); without it the comparison figures are left out.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bench.common import parse_args, pin_cores, report
from bench.scenes import rendered_steps
from common.wire.codec import encode
from common.wire.convert import LABEL_FIELDS, batch_from_steps, training_pairs
from common.wire.messages import TransitionBatch
from services.replay.core import ReplayCore

BATCH = 64
TORCHRL_BATCHES = 100
"""Batches per torchrl insert run: raw tensors take 131 KB a transition, so 840 MB of storage each."""


def batches(dataset: str, count: int) -> list[TransitionBatch]:
    """`count` batches of 64 rendered expert transitions (reused under new seqs: the core does not care)."""
    steps = rendered_steps(4 * BATCH, dataset, **({"max_steps": 2048} if dataset == "rc-v" else {}))
    chunks = [steps[i : i + BATCH] for i in range(0, len(steps), BATCH)]
    return [batch_from_steps("bench", seq, chunks[seq % len(chunks)]) for seq in range(count)]


def inserts_per_s(items: list[TransitionBatch], capacity: int) -> float:
    """Transitions/s through ReplayCore.insert with fsync (a fresh journal in a temporary folder)."""
    with tempfile.TemporaryDirectory() as folder:
        core = ReplayCore(folder, capacity)
        start = time.perf_counter()
        for batch in items:
            core.insert(batch)
        seconds = time.perf_counter() - start
        core.close()
    return len(items) * BATCH / seconds


def raw_tensors(batch: TransitionBatch) -> dict[str, Any]:
    """A batch as a PyTorch user stores it: stacked raw tensors, one row per transition."""
    import torch

    pairs = training_pairs(batch)
    columns: dict[str, np.ndarray] = {
        "image": np.stack([obs["image"] for obs, _ in pairs]),
        "target_image": np.stack([obs["target_image"] for obs, _ in pairs]),
        "phase": np.array([obs["phase"] for obs, _ in pairs], np.int64),
        "click_mask": np.stack([label.click_mask for _, label in pairs]),
        "release_mask": np.stack([label.release_mask for _, label in pairs]),
        "reward": np.array([t.reward for t in batch.transitions], np.float32),
        "done": np.array([t.last for t in batch.transitions]),
    }
    for key in (*LABEL_FIELDS, "click", "release"):
        columns[key] = np.array([np.asarray(label.action[key], np.int64) for _, label in pairs])
    return {key: torch.from_numpy(np.ascontiguousarray(value)) for key, value in columns.items()}


def torchrl_figures(items: list[TransitionBatch], repeats: int, samples: int) -> dict[str, float]:
    """Inserts/s, sample64 p50 and bytes per transition of torchrl's buffers; {} without torchrl."""
    if importlib.util.find_spec("torchrl") is None:
        print("  torchrl is not installed (`make bench-deps`): no comparison with torchrl's ReplayBuffer")
        return {}
    import torch
    from tensordict import TensorDict
    from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # one INFO line per storage otherwise
    if hasattr(os, "sched_getaffinity"):
        torch.set_num_threads(len(os.sched_getaffinity(0)))  # as many threads as the cores pinned to
    distinct = {}
    for batch in items:  # the batches repeat 4 chunks of steps; each is converted once
        key = batch.transitions[0].episode_id, batch.transitions[0].index
        if key not in distinct:
            distinct[key] = TensorDict(raw_tensors(batch), batch_size=[BATCH])
    rows = [distinct[b.transitions[0].episode_id, b.transitions[0].index] for b in items]
    capacity = len(rows) * BATCH
    storages: dict[str, Callable[[str], Any]] = {
        "tensor": lambda folder: LazyTensorStorage(capacity),
        "memmap": lambda folder: LazyMemmapStorage(capacity, scratch_dir=folder),
    }
    figures: dict[str, float] = {}
    for kind, storage in storages.items():
        rates, timings = [], []
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as folder:
                buffer = ReplayBuffer(storage=storage(folder), batch_size=BATCH)
                start = time.perf_counter()
                for row in rows:
                    buffer.extend(row)
                rates.append(capacity / (time.perf_counter() - start))
                for _ in range(samples // repeats):
                    start = time.perf_counter()
                    buffer.sample()
                    timings.append(time.perf_counter() - start)
                del buffer  # its memory map goes before its folder
        figures[f"torchrl_{kind}_inserts_per_s"] = round(statistics.median(rates), 1)
        figures[f"torchrl_{kind}_sample64_p50_ms"] = round(1000 * statistics.median(timings), 3)
    figures["torchrl_bytes_per_transition"] = float(sum(v[0].nbytes for v in rows[0].values()))
    return figures


def main(argv: Sequence[str] | None = None) -> None:
    """Measure and print the figures, then the JSON line."""
    args = parse_args(__doc__ or "", argv)
    print(f"replay: {pin_cores(args.cores)}")
    count = 40 if args.quick else 400
    rc8 = batches("rc-8", count)
    rcv = batches("rc-v", 8)
    rates = [inserts_per_s(rc8, capacity=32768) for _ in range(3 if args.quick else 5)]
    with tempfile.TemporaryDirectory() as folder:
        core = ReplayCore(folder, 32768, sync=False)
        for batch in rc8:
            core.insert(batch)
        rng = np.random.default_rng(0)
        timings = []
        for _ in range(50 if args.quick else 500):
            start = time.perf_counter()
            encode(core.sample(64, rng))  # what the service does per request: draw and encode the reply
            timings.append(time.perf_counter() - start)
        core.close()
    torchrl = torchrl_figures(
        rc8[: TORCHRL_BATCHES // 10 if args.quick else TORCHRL_BATCHES],
        repeats=2 if args.quick else 5,
        samples=40 if args.quick else 500,
    )
    figures = {
        "inserts_per_s": round(statistics.median(rates), 1),
        "sample64_p50_ms": round(1000 * statistics.median(timings), 3),
        "bytes_per_transition_rc8": round(statistics.median(len(encode(b)) / BATCH for b in rc8[:4]), 1),
        "bytes_per_transition_rcv": round(statistics.median(len(encode(b)) / BATCH for b in rcv[:4]), 1),
    }
    print(
        f"  durable inserts (fsync per batch of {BATCH}), RC-8: {figures['inserts_per_s']:,.0f} transitions/s"
    )
    print(f"  sample of 64 (drawn and encoded) from {len(rc8) * BATCH}: p50 {figures['sample64_p50_ms']} ms")
    print(
        f"  journal bytes per transition (images zstd, masks packed, instruction images once per batch): "
        f"RC-8 {figures['bytes_per_transition_rc8']:,.0f}, RC-V {figures['bytes_per_transition_rcv']:,.0f}"
    )
    units = {
        "inserts_per_s": "transitions/s",
        "sample64_p50_ms": "ms",
        "bytes_per_transition_rc8": "B",
        "bytes_per_transition_rcv": "B",
    }
    if torchrl:
        figures |= torchrl
        figures["inserts_vs_torchrl_memmap"] = round(
            figures["inserts_per_s"] / torchrl["torchrl_memmap_inserts_per_s"], 3
        )
        best = min(torchrl["torchrl_tensor_sample64_p50_ms"], torchrl["torchrl_memmap_sample64_p50_ms"])
        figures["sample64_vs_torchrl"] = round(best / figures["sample64_p50_ms"], 3)
        units |= {name: "transitions/s" for name in torchrl if name.endswith("_inserts_per_s")}
        units |= {name: "ms" for name in torchrl if name.endswith("_p50_ms")}
        units["torchrl_bytes_per_transition"] = "B"
        units["inserts_vs_torchrl_memmap"] = "ours / torchrl memmap inserts/s (>1: ours faster)"
        units["sample64_vs_torchrl"] = "torchrl's faster sample64 p50 / ours (>1: ours faster)"
        for kind, what in (("tensor", "in memory"), ("memmap", "memory-mapped")):
            print(
                f"  torchrl ReplayBuffer, {what} ({figures['torchrl_bytes_per_transition']:,.0f} B raw a "
                f"transition): {figures[f'torchrl_{kind}_inserts_per_s']:,.0f} inserts/s, sample64 p50 "
                f"{figures[f'torchrl_{kind}_sample64_p50_ms']} ms"
            )
        print(
            f"  ours vs torchrl: inserts x{figures['inserts_vs_torchrl_memmap']} (vs memmap), "
            f"sample64 x{figures['sample64_vs_torchrl']} (vs torchrl's faster)"
        )
    report("replay", figures, units)


if __name__ == "__main__":
    main()
