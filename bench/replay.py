"""Replay service core: durable inserts/s, sample64 latency and bytes per transition on RC-8 and RC-V.

In the same run, the same RC-8 transitions through the peer a PyTorch user would pick: torchrl's
ReplayBuffer with LazyTensorStorage (in memory) and LazyMemmapStorage (memory-mapped files in a
temporary folder, not fsynced), holding raw tensors (image, instruction image, label fields, bool
masks), timed refilling a full buffer (its first fill, into fresh pages, takes about twice as long).
Ours is timed from an empty store, journal files created as it goes. torchrl is optional
(`make bench-deps`); without it the comparison figures are left out.
"""

from __future__ import annotations

import importlib.util
import logging
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np

from bench.common import parse_args, pin_cores, report
from bench.scenes import rendered_steps
from common.train.transitions import LABEL_FIELDS, batch_from_steps
from common.wire.codec import decode, encode
from common.wire.images import decompress_image
from common.wire.messages import SampleBatch, TransitionBatch
from services.replay.core import ReplayCore

BATCH = 64
TORCHRL_BATCHES = 100
"""torchrl buffers hold this many batches: raw tensors take 131 KB a transition, so 840 MB each."""


def batches(dataset: str, count: int) -> list[TransitionBatch]:
    """`count` batches of 64 rendered expert transitions (reused under new seqs: the core does not care)."""
    steps = rendered_steps(4 * BATCH, dataset, **({"max_steps": 2048} if dataset == "rc-v" else {}))
    chunks = [steps[i : i + BATCH] for i in range(0, len(steps), BATCH)]
    return [batch_from_steps("bench", seq, chunks[seq % len(chunks)]) for seq in range(count)]


def inserts_per_s(items: list[TransitionBatch], capacity: int) -> float:
    """Transitions/s as the replay service takes them: payload decoded, then inserted with fsync.

    The journal is fresh, in a temporary folder; the payloads are encoded beforehand, as actors do.
    """
    payloads = [encode(batch) for batch in items]  # what the actors send (encoded on their side)
    with tempfile.TemporaryDirectory() as folder:
        core = ReplayCore(folder, capacity)
        start = time.perf_counter()
        for payload in payloads:
            core.insert(decode(payload, TransitionBatch), payload=payload)
        seconds = time.perf_counter() - start
        core.close()
    return len(items) * BATCH / seconds


def sample_to_batch_ms(samples: Sequence[SampleBatch]) -> float:
    """Median ms from a SampleBatch to the tensors of a PolicyBatch, as the learner collates it (CPU)."""
    from common.policy.batch import collate
    from common.train.config import train_preset
    from common.train.model import policy_config_for

    config = policy_config_for(train_preset("rc2-cpu", dataset="rc-8"))
    timings = []
    for sample in samples:
        start = time.perf_counter()
        collate(sample.transitions, sample.instructions, config)
        timings.append(time.perf_counter() - start)
    return 1000 * statistics.median(timings)


def raw_tensors(batch: TransitionBatch) -> dict[str, Any]:
    """A batch as a PyTorch user stores it: stacked raw tensors, one row per transition."""
    import torch

    rows = batch.transitions
    shape = rows[0].image_shape
    images = {(i.episode_id, i.digest): decompress_image(i.image, shape) for i in batch.instructions}
    blank = np.zeros(shape, np.uint8)

    def masks(name: str) -> np.ndarray:
        packed = np.stack([np.frombuffer(getattr(t, name), np.uint8) for t in rows])
        return np.unpackbits(packed, axis=1, count=shape[0] * shape[1]).reshape(len(rows), *shape[:2])

    columns: dict[str, np.ndarray] = {
        "image": np.stack([decompress_image(t.image, shape) for t in rows]),
        "target_image": np.stack([images.get((t.episode_id, t.instruction), blank) for t in rows]),
        "phase": np.array([t.phase for t in rows], np.int64),
        "click_mask": masks("click_mask").astype(bool),
        "release_mask": masks("release_mask").astype(bool),
        "reward": np.array([t.reward for t in rows], np.float32),
        "done": np.array([t.last for t in rows]),
    }
    for key in (*LABEL_FIELDS, "click", "release"):
        columns[key] = np.array([getattr(t, key) for t in rows], np.int64)
    return {key: torch.from_numpy(np.ascontiguousarray(value)) for key, value in columns.items()}


class Peer:
    """A torchrl ReplayBuffer over the same transitions, filled once (untimed), then refilled and sampled."""

    def __init__(self, buffer: Any, rows: Sequence[Any]) -> None:
        self.buffer = buffer
        self.rows = rows
        self.refill()  # the first fill pays for fresh pages: about twice the time of a refill

    def refill(self) -> float:
        """Transitions/s overwriting the full buffer with every row again, as in a long run."""
        start = time.perf_counter()
        for row in self.rows:
            self.buffer.extend(row)
        return len(self.rows) * BATCH / (time.perf_counter() - start)

    def sample(self) -> object:
        """64 transitions, drawn uniformly (the buffer's batch size)."""
        return self.buffer.sample()


@contextmanager
def torchrl_peers(items: Sequence[TransitionBatch]) -> Iterator[dict[str, Peer]]:
    """The torchrl buffers of `items` as raw tensors: "tensor" (in memory), "memmap"; {} without torchrl."""
    if importlib.util.find_spec("torchrl") is None:
        print("  torchrl is not installed (`make bench-deps`): no comparison with torchrl's ReplayBuffer")
        yield {}
        return
    import torch
    from tensordict import TensorDict
    from torchrl.data import LazyMemmapStorage, LazyTensorStorage, ReplayBuffer

    logging.getLogger("torchrl").setLevel(logging.WARNING)  # one INFO line per storage otherwise
    if hasattr(os, "sched_getaffinity"):
        torch.set_num_threads(len(os.sched_getaffinity(0)))  # as many threads as the cores pinned to
    distinct: dict[tuple[int, int], Any] = {}
    for batch in items:  # the batches repeat 4 chunks of steps; each is converted once
        key = batch.transitions[0].episode_id, batch.transitions[0].index
        if key not in distinct:
            distinct[key] = TensorDict(raw_tensors(batch), batch_size=[BATCH])
    rows = [distinct[b.transitions[0].episode_id, b.transitions[0].index] for b in items]
    capacity = len(rows) * BATCH
    with tempfile.TemporaryDirectory() as folder:
        peers = {
            "tensor": Peer(ReplayBuffer(storage=LazyTensorStorage(capacity), batch_size=BATCH), rows),
            "memmap": Peer(
                ReplayBuffer(storage=LazyMemmapStorage(capacity, scratch_dir=folder), batch_size=BATCH), rows
            ),
        }
        try:
            yield peers
        finally:
            peers.clear()  # the memory maps go before their folder


def main(argv: Sequence[str] | None = None) -> None:
    """Measure and print the figures, then the JSON line."""
    args = parse_args(__doc__ or "", argv)
    print(f"replay: {pin_cores(args.cores)}")
    count = 40 if args.quick else 400
    repeats = 3 if args.quick else 5
    rc8 = batches("rc-8", count)
    rcv = batches("rc-v", 8)
    inserts: dict[str, list[float]] = {"ours": []}
    timings: dict[str, list[float]] = {"ours": []}
    theirs = rc8[: TORCHRL_BATCHES // (10 if args.quick else 1)]
    with tempfile.TemporaryDirectory() as folder, torchrl_peers(theirs) as peers:
        core = ReplayCore(folder, 32768, sync=False)
        for batch in rc8:
            core.insert(batch)
        rng = np.random.default_rng(0)
        samplers: dict[str, Callable[[], object]] = {
            # What the service does per request: draw and encode the reply.
            "ours": lambda: encode(core.sample(64, rng)),
            **{kind: peer.sample for kind, peer in peers.items()},
        }
        # Ours and torchrl's in turns, so that the machine's noise falls on all of them alike.
        for _ in range(repeats):
            inserts["ours"].append(inserts_per_s(rc8, capacity=32768))
            for kind, peer in peers.items():
                inserts.setdefault(kind, []).append(peer.refill())
        for _ in range(50 if args.quick else 500):
            for kind, sample in samplers.items():
                start = time.perf_counter()
                sample()
                timings.setdefault(kind, []).append(time.perf_counter() - start)
        drawn = [core.sample(64, rng) for _ in range(50 if args.quick else 500)]
        to_batch = sample_to_batch_ms(drawn)
        core.close()
        raw_bytes = {
            kind: float(sum(v[0].nbytes for v in peer.rows[0].values())) for kind, peer in peers.items()
        }
    figures = {
        "inserts_per_s": round(statistics.median(inserts["ours"]), 1),
        # The capacity model's replay cost (docs/services.md): decode, validate, journal with fsync, ack.
        "replay_insert_ms_per_batch": round(1000 * BATCH / statistics.median(inserts["ours"]), 3),
        "sample64_p50_ms": round(1000 * statistics.median(timings["ours"]), 3),
        "sample64_to_batch_ms": round(to_batch, 3),
        "bytes_per_transition_rc8": round(statistics.median(len(encode(b)) / BATCH for b in rc8[:4]), 1),
        "bytes_per_transition_rcv": round(statistics.median(len(encode(b)) / BATCH for b in rcv[:4]), 1),
    }
    print(
        f"  durable inserts (fsync per batch of {BATCH}), RC-8: {figures['inserts_per_s']:,.0f} transitions/s"
    )
    print(f"  sample of 64 (drawn and encoded) from {len(rc8) * BATCH}: p50 {figures['sample64_p50_ms']} ms")
    print(f"  a SampleBatch of 64 to the tensors of a PolicyBatch (collate): p50 {to_batch:.3f} ms")
    print(
        f"  journal bytes per transition (images zstd, masks packed, instruction images once per batch): "
        f"RC-8 {figures['bytes_per_transition_rc8']:,.0f}, RC-V {figures['bytes_per_transition_rcv']:,.0f}"
    )
    units = {
        "inserts_per_s": "transitions/s",
        "replay_insert_ms_per_batch": "ms of one core per batch of 64 (decode, validate, fsync)",
        "sample64_p50_ms": "ms",
        "sample64_to_batch_ms": "ms",
        "bytes_per_transition_rc8": "B",
        "bytes_per_transition_rcv": "B",
    }
    if raw_bytes:
        for kind, what in (("tensor", "in memory"), ("memmap", "memory-mapped")):
            figures[f"torchrl_{kind}_inserts_per_s"] = round(statistics.median(inserts[kind]), 1)
            figures[f"torchrl_{kind}_sample64_p50_ms"] = round(1000 * statistics.median(timings[kind]), 3)
            units[f"torchrl_{kind}_inserts_per_s"] = "transitions/s"
            units[f"torchrl_{kind}_sample64_p50_ms"] = "ms"
            print(
                f"  torchrl ReplayBuffer, {what} ({raw_bytes[kind]:,.0f} B raw a transition): "
                f"{figures[f'torchrl_{kind}_inserts_per_s']:,.0f} inserts/s refilling {len(theirs) * BATCH}, "
                f"sample64 p50 {figures[f'torchrl_{kind}_sample64_p50_ms']} ms"
            )
        figures["torchrl_bytes_per_transition"] = raw_bytes["memmap"]
        units["torchrl_bytes_per_transition"] = "B"
        paired = [ours / memmap for ours, memmap in zip(inserts["ours"], inserts["memmap"], strict=True)]
        figures["inserts_vs_torchrl_memmap"] = round(statistics.median(paired), 3)
        units["inserts_vs_torchrl_memmap"] = "median over turns of ours / torchrl memmap inserts/s (>1: ours)"
        best = min(figures["torchrl_tensor_sample64_p50_ms"], figures["torchrl_memmap_sample64_p50_ms"])
        figures["sample64_vs_torchrl"] = round(best / figures["sample64_p50_ms"], 3)
        units["sample64_vs_torchrl"] = "torchrl's faster sample64 p50 / ours (>1: ours faster)"
        print(
            f"  ours vs torchrl: inserts x{figures['inserts_vs_torchrl_memmap']} (vs memmap), "
            f"sample64 x{figures['sample64_vs_torchrl']} (vs torchrl's faster)"
        )
    report("replay", figures, units)


if __name__ == "__main__":
    main()
