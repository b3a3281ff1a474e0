"""`instructionet replay`: the replay service (services/replay)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.args import at_least
from common.wire.topics import MAX_SHARDS
from services.config import BusConfig, ServiceConfig
from services.replay.config import ReplayConfig, parse_mode_weights

_D = ReplayConfig  # the defaults


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `replay` command."""
    p = subparsers.add_parser(
        "replay",
        help="run the replay service: durable FIFO of transitions, acks, rate-limited samples",
        description="The replay service (docs/services.md): stores the actors' transition batches durably "
        "in --dir, acknowledges them, and answers the learner's sample queries.",
    )
    BusConfig.add_arguments(p)
    p.add_argument("--dir", type=Path, required=True, help="data folder (the journal; a restart resumes it)")
    p.add_argument(
        "--capacity", type=at_least(1), default=_D.capacity, help=f"transitions kept (default {_D.capacity})"
    )
    p.add_argument(
        "--samples-per-insert",
        type=float,
        default=_D.samples_per_insert,
        help="rate limit (default: none); e.g. 2 for the paper",
    )
    p.add_argument(
        "--min-size", type=at_least(1), default=_D.min_size, help="transitions before the first sample"
    )
    p.add_argument(
        "--tolerance", type=at_least(1), default=_D.tolerance, help="samples either side may run ahead"
    )
    p.add_argument(
        "--max-sample",
        type=at_least(1),
        default=_D.max_sample,
        help=f"most transitions one sample request may ask for (default {_D.max_sample})",
    )
    p.add_argument(
        "--mode-weights",
        type=parse_mode_weights,
        default={},
        metavar="MODE=W,...",
        help="sample a transition in proportion to its expert mode's weight, e.g. insert=2,assemble=2 "
        "(a mode not named: 1; default: uniform, the paper's)",
    )
    p.add_argument("--name", default=_D.name, help="this instance's name")
    p.add_argument(
        "--shard",
        type=at_least(0, MAX_SHARDS - 1),
        default=_D.shard,
        metavar="K",
        help="this replay's shard of a sharded run: its keys end in K (default: the run's only replay; "
        "the actors and the learner take --replay-shards)",
    )
    ServiceConfig.add_arguments(p, _D.service)
    p.set_defaults(func=_replay)


def _replay(args: argparse.Namespace) -> int:
    from services.replay.main import run

    run(ReplayConfig.from_args(args))
    return 0
