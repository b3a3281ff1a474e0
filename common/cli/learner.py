"""The `instructionet learner` command: the learner service (services/learner)."""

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
)


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `learner` command."""
    p = subparsers.add_parser(
        "learner",
        help="run the learner service: train on replay samples, publish versioned weights",
        description="The learner service (docs/services.md): pulls sample batches from the replay, trains "
        "the preset's policy, publishes its weights every --publish-every steps, answers late joiners, and "
        "checkpoints in --dir (a restart resumes it, versions never go down).",
    )
    add_bus_options(p)
    p.add_argument(
        "--preset", default="rc2-cpu", help="training preset, common/train/config.py (default rc2-cpu)"
    )
    p.add_argument("--dir", type=Path, required=True, help="folder of the checkpoint (a restart resumes it)")
    p.add_argument(
        "--device", choices=("auto", "cpu", "cuda"), default="auto", help="auto: CUDA if there is one"
    )
    p.add_argument(
        "--publish-every", type=at_least(1), default=50, help="train steps between weight versions (50)"
    )
    p.add_argument(
        "--checkpoint-every", type=at_least(1), default=200, help="train steps between checkpoints (200)"
    )
    p.add_argument(
        "--batch-size", type=at_least(1), default=None, help="transitions per step (default: the preset's)"
    )
    p.add_argument("--name", default="learner", help="this instance's name")
    add_service_options(p, metrics_port=9103)
    p.add_argument(
        "--threads",
        type=at_least(1),
        default=1,
        help="torch CPU threads (default 1: more oversubscribe shared cores; raise it on a box of its own)",
    )
    p.set_defaults(func=_learner)


def _learner(args: argparse.Namespace) -> int:
    from common.errors import InstructioNetError
    from common.train.config import train_preset
    from common.wire import topics
    from services.learner.main import run

    check_service_options(args)

    try:
        topics.name("instance", args.name)
    except ValueError as exc:
        raise InstructioNetError(f"--name: {exc}") from None
    train_preset(args.preset)  # an unknown preset is an error before anything connects
    run(
        connect=connect_endpoints(args),
        bus_config=bus_config(args),
        run_name=run_name(args),
        preset=args.preset,
        folder=args.dir,
        device=args.device,
        publish_every=args.publish_every,
        checkpoint_every=args.checkpoint_every,
        batch_size=args.batch_size,
        name=args.name,
        status_every=args.status_every,
        metrics_port=args.metrics_port,
        metrics_addr=args.metrics_addr,
        threads=args.threads,
    )
    return 0
