"""Replay service core: durable inserts/s, sample64 latency and bytes per transition on RC-8 and RC-V."""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Sequence

import numpy as np

from bench.common import parse_args, pin_cores, report
from bench.scenes import rendered_steps
from common.wire.codec import encode
from common.wire.convert import batch_from_steps
from common.wire.messages import TransitionBatch
from services.replay.core import ReplayCore

BATCH = 64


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
    report("replay", figures, units)


if __name__ == "__main__":
    main()
