"""Policy model speed: training samples/s (forward + backward + AdamW) and ms per action, per preset."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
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


def act_ms(config: PolicyConfig, rows: int, repeats: int) -> float:
    """Median ms per action of LearnedPolicy.act (argmax) on observation dicts, for assemble actions.

    The mode head is biased to ASSEMBLE, the most expensive action: both dense decoders run.
    """
    torch.manual_seed(0)
    model = InstructioNet(config)
    output = list(model.heads["mode"].children())[-1]
    assert isinstance(output, torch.nn.Linear)
    with torch.no_grad():
        output.bias[Mode.ASSEMBLE] = 1e3
    policy = LearnedPolicy(model, sample=False)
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
    policy.act(batch, rng)  # warm-up
    seconds = time_repeats(lambda _: policy.act(batch, rng), repeats)
    return 1000 * float(np.median(seconds)) / rows


def _threads_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch intra-op threads (default 1: the figures are per core; on a busy machine a second "
        "thread waiting for a descheduled one makes inference up to 100x slower)",
    )


def main(argv: Sequence[str] | None = None) -> None:
    """Run the benchmark and print its figures."""
    args = parse_args(__doc__ or "", argv, _threads_argument)
    pinned = pin_cores(args.cores)
    torch.set_num_threads(args.threads)
    print(f"learner: {pinned}, torch {torch.__version__}, {torch.get_num_threads()} threads")
    quick = args.quick
    figures: dict[str, float] = {}
    units: dict[str, str] = {}

    def record(key: str, value: float, unit: str, note: str) -> None:
        figures[key], units[key] = round(value, 2), unit
        print(f"  {key}: {value:.2f} {unit} ({note})", flush=True)

    print("learner: synthetic 128x128 batches of uniform modes; medians of repeated steps")
    click_rows, release_rows = decoder_rows(
        synthetic_batch(preset("tiny"), 64, torch.Generator().manual_seed(0))
    )
    record("click_decoder_rows_b64", click_rows, "rows", "of the batch of 64 the click decoder runs on")
    record("release_decoder_rows_b64", release_rows, "rows", "of the batch of 64 the release decoder runs on")
    every = train_samples_per_s(preset("tiny"), 64, 2 if quick else 5, assemble_only=True)
    record("tiny_train_samples_per_s_all_rows", every, "samples/s", "batch 64, both decoders on every row")
    for name in ("tiny", "small"):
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
    # The paper preset is a GPU model; on a CPU a batch-16 step takes several seconds.
    record(
        "paper_train_samples_per_s_cpu",
        train_samples_per_s(paper, 16, 1 if quick else 3, warm_up=not quick),
        "samples/s",
        "batch 16",
    )
    record("paper_act_ms", act_ms(paper, 1, 3 if quick else 10), "ms", "per action, batch 1")
    report("learner", figures, units)


if __name__ == "__main__":
    main()
