"""Policy model speed: training samples/s (forward + backward + AdamW) and ms per action, per preset.

`--device cpu` (the default) gives the CPU figures; `--device cuda` gives the `_gpu` figures of the
small and paper presets instead: the learner's step as `LearnerCore.step` runs it there (bfloat16
autocast, the paper's fused AdamW, gradient clipping, cursor dropout), batch 64, and ms per action at
batch 1 and 32. `--compile` compiles the training forward with torch.compile (docs/gpu.md).
`--quick` (the test's smoke run) measures the CPU figures of the tiny and paper presets only, the paper's
training step at batch 4 in place of 16.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from bench.common import median_rate, parse_args, pin_cores, report, time_repeats
from common.env.spaces import Mode
from common.policy.act import LearnedPolicy
from common.policy.batch import PolicyBatch
from common.policy.config import PolicyConfig, preset
from common.policy.losses import compute_loss
from common.policy.network import HEADS, Choices, InstructioNet, active_heads, head_sizes
from common.policy.obs import ObsTensors
from common.rollout.policy import PolicyInput
from common.train.config import train_preset
from common.train.learner import LearnerError, adamw, autocast, compile_model, resolve_device

GPU_PRESETS = ("small", "paper")
"""The policy presets `--device cuda` measures."""


def synthetic_batch(
    config: PolicyConfig, rows: int, generator: torch.Generator, assemble_only: bool = False
) -> PolicyBatch:
    """Random images and labels of the right shapes; every row's masks hold a few pixels.

    Modes are uniform over the nine (4 of 9 read a click, 1 of 9 a release: RC-2's expert rows are
    36% and 9%), or all ASSEMBLE with `assemble_only`: both dense decoders on every row, the cost of
    a step before they ran only where read.
    """
    size = config.image_size

    def draw(high: int, *shape: int) -> torch.Tensor:
        return torch.randint(0, high, shape or (rows,), generator=generator)

    sizes = head_sizes(config)
    expert = Choices(
        mode=torch.full((rows,), int(Mode.ASSEMBLE)) if assemble_only else draw(len(Mode)),
        rotation=draw(sizes["rotation"]),
        translation=draw(sizes["translation"]),
        shape=draw(sizes["shape"]),
        color=draw(sizes["color"]),
        button=draw(2),
        click=draw(size, rows, 2),
        release=draw(size, rows, 2),
    )
    obs = ObsTensors(
        torch.rand(rows, 3, size, size, generator=generator),
        torch.rand(rows, 3, size, size, generator=generator),
        draw(2),
        draw(config.num_colors, rows, 2) if config.recolor else None,
    )
    masks = [torch.rand(rows, size, size, generator=generator) < 0.002 for _ in range(2)]
    for mask, pixel in zip(masks, (expert.click, expert.release), strict=True):
        mask[torch.arange(rows), pixel[:, 0], pixel[:, 1]] = True
    return PolicyBatch(obs, expert, *masks)


def decoder_rows(batch: PolicyBatch) -> tuple[int, int]:
    """Rows of the batch the click and the release decoder run on."""
    gates = active_heads(batch.expert.mode)
    return int(gates[:, HEADS.index("click")].sum()), int(gates[:, HEADS.index("release")].sum())


def train_samples_per_s(
    config: PolicyConfig, rows: int, repeats: int, warm_up: bool = True, assemble_only: bool = False
) -> float:
    """Median training samples/s: teacher-forced forward, summed-probability loss, backward, AdamW step.

    The untimed warm-up step (allocator, oneDNN kernels) can be skipped where one step takes seconds.
    """
    torch.manual_seed(0)
    model = InstructioNet(config).train()
    # The paper's optimiser (section 4.8): AdamW, lr 5e-5, betas (0.9, 0.95), weight decay 0.1.
    optimizer = torch.optim.AdamW(model.parameters(), lr=5e-5, betas=(0.9, 0.95), weight_decay=0.1)
    batch = synthetic_batch(config, rows, torch.Generator().manual_seed(0), assemble_only)

    def step(_: int) -> None:
        loss = compute_loss(model, batch).total
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()

    if warm_up:
        step(0)
    return median_rate(step, rows, repeats)


def _synchronize(device: torch.device) -> None:
    """Wait for the device's queued work (CUDA runs asynchronously; the CPU has nothing to wait for)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def device_train_samples_per_s(
    config: PolicyConfig,
    rows: int,
    repeats: int,
    device: torch.device,
    *,
    warm_ups: int = 3,
    compile: bool = False,
) -> tuple[float, float]:
    """Median training samples/s of the learner's step on `device`, and its peak memory in GiB.

    The step is `LearnerCore.step`'s without the collate: the `rc2` preset's optimiser (AdamW, fused
    on CUDA), gradient clipping and cursor dropout, under the learner's autocast (bfloat16 on CUDA).
    Peak memory is CUDA's `max_memory_allocated` over the timed steps (0 on the CPU).
    """
    torch.manual_seed(0)
    model = InstructioNet(config).to(device).train()
    if compile:
        compile_model(model)
    train = train_preset("rc2")
    optimizer = adamw(model, train, device)
    batch = synthetic_batch(config, rows, torch.Generator().manual_seed(0)).to(device)

    def step(_: int) -> None:
        with autocast(device):
            loss = compute_loss(model, batch, train.cursor_dropout).total
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), train.grad_clip)
        optimizer.step()
        _synchronize(device)

    for _ in range(warm_ups):  # kernels chosen, memory pooled (and the graphs compiled, with --compile)
        step(0)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    rate = median_rate(step, rows, repeats)
    peak = torch.cuda.max_memory_allocated(device) / 2**30 if device.type == "cuda" else 0.0
    return rate, peak


def act_ms(
    config: PolicyConfig, rows: int, repeats: int, device: torch.device | None = None, warm_ups: int = 1
) -> float:
    """Median ms per action of LearnedPolicy.act (argmax) on observation dicts, for assemble actions.

    The mode head is biased to ASSEMBLE, the most expensive action: both dense decoders run. On
    `device` (default the CPU) as an actor or the evaluator runs there: float32, observations from
    host memory, actions back to it.
    """
    device = device or torch.device("cpu")
    torch.manual_seed(0)
    model = InstructioNet(config)
    output = list(model.heads["mode"].children())[-1]
    assert isinstance(output, torch.nn.Linear)
    with torch.no_grad():
        output.bias[Mode.ASSEMBLE] = 1e3
    policy = LearnedPolicy(model.to(device), device, sample=False)
    images = np.random.default_rng(0).integers(0, 256, (2, rows, config.image_size, config.image_size, 3))
    observations: list[dict[str, Any]] = [
        {
            "image": images[0, i].astype(np.uint8),
            "target_image": images[1, i].astype(np.uint8),
            "phase": i % 2,
        }
        for i in range(rows)
    ]
    batch = [PolicyInput(observation) for observation in observations]
    rng = np.random.default_rng(0)
    for _ in range(warm_ups):
        policy.act(batch, rng)
    seconds = time_repeats(lambda _: policy.act(batch, rng), repeats)
    return 1000 * float(np.median(seconds)) / rows


Record = Callable[[str, float, str, str], None]
"""record(key, value, unit, note): one figure of the final line, printed as it is measured."""


def device_figures(
    device: torch.device,
    record: Record,
    *,
    quick: bool = False,
    presets: Sequence[str] = GPU_PRESETS,
    rows: int = 64,
    compile: bool = False,
) -> None:
    """Record the `_gpu` figures of each preset measured on `device`.

    Training samples/s at batch `rows` and its peak memory; ms per action at batch 1 (`_act_ms_gpu`
    and `_act_ms_gpu_b1`) and at batch 32 (`_act_ms_gpu_b32`). Meant for CUDA; the tests run it on
    the CPU with the tiny preset, which takes the same branches but for the synchronisation and the
    memory figure.
    """
    for name in presets:
        config = preset(name)
        rate, peak = device_train_samples_per_s(
            config, rows, 5 if quick else 20, device, warm_ups=2 if quick else 5, compile=compile
        )
        note = f"batch {rows}, bf16 autocast, fused AdamW" + (", torch.compile" if compile else "")
        record(f"{name}_train_samples_per_s_gpu", rate, "samples/s", note)
        record(f"{name}_train_peak_gib_gpu", peak, "GiB", f"max_memory_allocated, batch {rows}")
        one = act_ms(config, 1, 10 if quick else 50, device, warm_ups=3)
        record(f"{name}_act_ms_gpu", one, "ms", "per action, batch 1")
        record(f"{name}_act_ms_gpu_b1", one, "ms", "per action, batch 1 (the same figure)")
        many = act_ms(config, 32, 3 if quick else 10, device, warm_ups=2)
        record(f"{name}_act_ms_gpu_b32", many, "ms", "per action, batch 32")


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (default 1: the figures are per core; on a busy machine a second "
        "thread waiting for a descheduled one makes inference up to 100x slower)",
    )
    parser.add_argument(
        "--device",
        choices=("cpu", "cuda"),
        default="cpu",
        help="cpu (default): the CPU figures; cuda: the _gpu figures of the small and paper presets",
    )
    parser.add_argument(
        "--compile",
        action="store_true",
        help="compile the training forward with torch.compile (off by default; not measured on a GPU here)",
    )


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv, _arguments)
    try:
        device = resolve_device(args.device)
    except LearnerError:
        print(
            f"error: --device {args.device}: no CUDA device is available here (torch {torch.__version__}); "
            "use --device cpu",
            file=sys.stderr,
        )
        raise SystemExit(2) from None
    if args.compile and device.type != "cuda":
        print("error: --compile measures the GPU figures; use it with --device cuda", file=sys.stderr)
        raise SystemExit(2)
    # N threads pinned to fewer than N cores spin against each other (tiny_act_ms 22 -> 1480 ms with
    # 2 threads on 1 core): pin at least as many cores as threads.
    pinned = pin_cores(max(args.cores, args.threads) if args.cores > 0 else 0)
    torch.set_num_threads(args.threads)
    print(f"learner: {pinned}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    quick = args.quick
    figures: dict[str, float] = {}
    units: dict[str, str] = {}

    def record(key: str, value: float, unit: str, note: str) -> None:
        figures[key], units[key] = round(value, 2), unit
        print(f"  {key}: {value:.2f} {unit} ({note})", flush=True)

    if device.type == "cuda":
        print(f"learner: {torch.cuda.get_device_name(device)}; synthetic 128x128 batches of uniform modes")
        device_figures(device, record, quick=quick, compile=args.compile)
        record("torch_compile", float(args.compile), "flag", "1: the training forward was compiled")
        report("learner", figures, units)
        return
    print("learner: synthetic 128x128 batches of uniform modes; medians of repeated steps")
    click_rows, release_rows = decoder_rows(
        synthetic_batch(preset("tiny"), 64, torch.Generator().manual_seed(0))
    )
    record("click_decoder_rows_b64", click_rows, "rows", "of the batch of 64 the click decoder runs on")
    record("release_decoder_rows_b64", release_rows, "rows", "of the batch of 64 the release decoder runs on")
    every = train_samples_per_s(preset("tiny"), 64, 1 if quick else 5, assemble_only=True)
    record("tiny_train_samples_per_s_all_rows", every, "samples/s", "batch 64, both decoders on every row")
    for name in ("tiny",) if quick else ("tiny", "small"):
        config = preset(name)
        for rows, suffix in ((16, "_b16"), (64, "")):
            repeats = (2 if name == "tiny" else 1) if quick else (5 if name == "tiny" else 3)
            rate = train_samples_per_s(config, rows, repeats)
            record(f"{name}_train_samples_per_s{suffix}", rate, "samples/s", f"batch {rows}")
            if (name, rows) == ("tiny", 64):
                ratio = rate / every
                record("tiny_decoders_on_read_rows_speedup", ratio, "x", "against both decoders on every row")
        for rows, suffix in ((1, ""), (32, "_b32")):
            repeats = (5 if rows == 1 else 2) if quick else (30 if rows == 1 else 5)
            record(f"{name}_act_ms{suffix}", act_ms(config, rows, repeats), "ms", f"per action, batch {rows}")
    paper = preset("paper")
    # The paper preset is a GPU model; on a CPU a batch-16 step takes several seconds (--quick: batch 4).
    paper_rows = 4 if quick else 16
    record(
        "paper_train_samples_per_s_cpu",
        train_samples_per_s(paper, paper_rows, 1 if quick else 3, warm_up=not quick),
        "samples/s",
        f"batch {paper_rows}",
    )
    record("paper_act_ms", act_ms(paper, 1, 3 if quick else 10), "ms", "per action, batch 1")
    report("learner", figures, units)


if __name__ == "__main__":
    main()
