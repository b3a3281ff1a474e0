"""The service commands of `instructionet`: `replay` (the actor, learner and evaluator come next)."""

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
    """The `replay` command."""
    p = subparsers.add_parser(
        "replay",
        help="run the replay service: durable FIFO of transitions, acks, rate-limited samples",
        description="The replay service (docs/services.md): stores the actors' transition batches durably "
        "in --dir, acknowledges them, and answers the learner's sample queries.",
    )
    add_bus_options(p)
    p.add_argument("--dir", type=Path, required=True, help="data folder (the journal; a restart resumes it)")
    p.add_argument("--capacity", type=at_least(1), default=32768, help="transitions kept (default 32768)")
    p.add_argument(
        "--samples-per-insert",
        type=float,
        default=None,
        help="rate limit (default: none); e.g. 2 for the paper",
    )
    p.add_argument("--min-size", type=at_least(1), default=1024, help="transitions before the first sample")
    p.add_argument("--tolerance", type=at_least(1), default=256, help="samples either side may run ahead")
    p.add_argument("--name", default="replay", help="this instance's name")
    add_service_options(p, metrics_port=9102)
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from common.errors import InstructioNetError
    from services.replay.main import run

    check_service_options(args)

    if args.samples_per_insert is not None and not args.samples_per_insert > 0:
        raise InstructioNetError(f"--samples-per-insert must be > 0, got {args.samples_per_insert}")
    run(
        connect=connect_endpoints(args),
        bus_config=bus_config(args),
        run_name=run_name(args),
        folder=args.dir,
        capacity=args.capacity,
        samples_per_insert=args.samples_per_insert,
        min_size=args.min_size,
        tolerance=args.tolerance,
        name=args.name,
        status_every=args.status_every,
        metrics_port=args.metrics_port,
        metrics_addr=args.metrics_addr,
    )
    return 0
