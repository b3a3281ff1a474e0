"""`instructionet evaluator`: the learner's policy versions on held-out test episodes, over the bus."""

from __future__ import annotations

import argparse
from pathlib import Path

from common.cli.args import (
    add_bus_options,
    add_service_options,
    at_least,
    bus_config,
    check_service_options,
    connect_endpoints,
    run_name,
    service_logging,
)

DEFAULT_EPISODES = 5
"""Test episodes per evaluation unless --episodes says otherwise: few, so that `instructionet up` on a
CPU evaluates often; the paper's table uses more (the preset's eval_episodes, `instructionet eval`)."""


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `evaluator` command."""
    p = subparsers.add_parser(
        "evaluator",
        help="run the evaluator: every V policy versions, test episodes, F1b/F1e/F1a/AED, MCAP logs",
        description="The evaluator (docs/services.md): follows the learner's weights and evaluates every "
        "--every V-th version with the policy alone on test scenes 0..N-1; appends each result to "
        "DIR/results.csv, logs the episodes to DIR/mcap/eval-v<version>.mcap and publishes an EvalReport.",
    )
    add_bus_options(p)
    p.add_argument("--preset", default="rc2-cpu", help="training preset: dataset and env options")
    p.add_argument("--dir", type=Path, required=True, help="results.csv and mcap/ go here")
    p.add_argument(
        "--episodes",
        type=at_least(1, 100_000),
        default=DEFAULT_EPISODES,
        help=f"test episodes per evaluation (default {DEFAULT_EPISODES})",
    )
    p.add_argument(
        "--every", type=at_least(1), default=1, help="evaluate every V-th policy version (default 1)"
    )
    p.add_argument("--dataset", default=None, help="evaluate on this dataset (default: the preset's)")
    p.add_argument("--sample", action="store_true", help="sample every head (default: argmax)")
    p.add_argument(
        "--no-labels",
        dest="labels",
        action="store_false",
        help="no expert labels in the MCAP logs (by default the expert labels every state it sees)",
    )
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="auto: cuda if any")
    p.add_argument(
        "--threads",
        type=at_least(1, 256),
        default=1,
        help="torch threads (default 1: on shared CPU cores more threads were measured slower)",
    )
    p.add_argument("--name", default="evaluator", help="this instance's name")
    add_service_options(p, metrics_port=9104)
    p.set_defaults(func=_evaluator)


def _device(choice: str) -> str:
    import torch

    from common.errors import InstructioNetError

    if choice == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if choice == "cuda" and not torch.cuda.is_available():
        raise InstructioNetError("--device cuda: no CUDA device is available (use --device cpu)")
    return choice


def _evaluator(args: argparse.Namespace) -> int:
    from common.data.registry import DATASETS
    from common.errors import InstructioNetError
    from common.train.config import train_preset
    from common.wire import topics
    from services.evaluator.main import run

    check_service_options(args)

    config = train_preset(args.preset)
    if args.dataset is not None:
        if args.dataset not in DATASETS:
            raise InstructioNetError(
                f"--dataset: unknown dataset {args.dataset!r}; known: {', '.join(DATASETS)}"
            )
        config = train_preset(args.preset, dataset=args.dataset)
    try:
        topics.name("evaluator", args.name)
    except ValueError as exc:
        raise InstructioNetError(f"--name: {exc}") from None
    connect, bus, bus_run = connect_endpoints(args), bus_config(args), run_name(args)
    device = _device(args.device)
    service_logging()
    run(
        connect=connect,
        bus_config=bus,
        run_name=bus_run,
        config=config,
        preset=args.preset,
        folder=args.dir,
        episodes=args.episodes,
        every=args.every,
        sample=args.sample,
        labels=args.labels,
        device=device,
        threads=args.threads,
        name=args.name,
        status_every=args.status_every,
        metrics_port=args.metrics_port,
        metrics_addr=args.metrics_addr,
    )
    return 0
