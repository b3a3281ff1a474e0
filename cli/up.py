"""`instructionet up`: the embedded default, every service as a process on 127.0.0.1, one run directory."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.args import at_least
from common.wire.topics import MAX_SHARDS
from services.config import DEVICES
from services.launcher.config import UpConfig

_D = UpConfig  # the defaults


def _fraction(text: str) -> float:
    value = float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in [0, 1], got {value}")
    return value


def _non_negative(text: str) -> float:
    value = float(text)
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `up` command."""
    p = subparsers.add_parser(
        "up",
        help="run the whole system on this machine: router, replay, learner, evaluator, N actors",
        description="The embedded default (docs/services.md): starts the router, the replay, the learner, "
        "the evaluator and --actors actors as separate processes on 127.0.0.1, prints live progress, and "
        "stops them all cleanly on Ctrl-C (or after --minutes). Everything goes under --out: logs/, "
        "replay/, learner/, eval/ (results.csv, mcap/) and ports.json.",
    )
    p.add_argument(
        "--preset", default=_D.preset, help=f"training preset (default {_D.preset}: tiny model, CPU)"
    )
    p.add_argument(
        "--actors", type=at_least(1, 64), default=_D.actors, help=f"actor processes (default {_D.actors})"
    )
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<run>)")
    p.add_argument("--run", default=_D.run, help=f"the run's name: the bus key prefix (default {_D.run})")
    p.add_argument(
        "--minutes", type=_non_negative, default=None, help="stop after this long (default: Ctrl-C)"
    )
    p.add_argument(
        "--router-port",
        type=at_least(1, 65535),
        default=_D.router_port,
        help=f"router port (default {_D.router_port})",
    )
    p.add_argument(
        "--metrics-base",
        type=at_least(1, 65000),
        default=_D.metrics_base,
        help="replay's metrics port; learner, evaluator, actors take the next ones "
        f"(default {_D.metrics_base})",
    )
    p.add_argument(
        "--envs", type=at_least(1, 1024), default=_D.envs, help="envs per actor (default: preset's)"
    )
    p.add_argument("--alpha", type=_fraction, default=_D.alpha, help="the expert's share (default: preset's)")
    p.add_argument(
        "--samples-per-insert",
        type=_non_negative,
        default=_D.samples_per_insert,
        help="the replay's rate limit (default: the preset's; 0: off, actors run free)",
    )
    p.add_argument(
        "--min-size", type=at_least(1), default=_D.min_size, help="transitions before the first sample"
    )
    p.add_argument(
        "--publish-every", type=at_least(1), default=_D.publish_every, help="learner steps per weight version"
    )
    p.add_argument(
        "--eval-every", type=at_least(1), default=_D.eval_every, help="weight versions between evaluations"
    )
    p.add_argument(
        "--eval-episodes", type=at_least(1), default=_D.eval_episodes, help="test episodes per evaluation"
    )
    p.add_argument("--device", default=_D.device, choices=DEVICES, help="the learner's device")
    p.add_argument("--seed", type=at_least(0), default=_D.seed, help="actor i acts with seed SEED+i")
    p.add_argument(
        "--replay-shards",
        type=at_least(1, MAX_SHARDS),
        default=_D.replay_shards,
        metavar="N",
        help="replay processes, the actors spread over them by run id "
        f"(default {_D.replay_shards}; docs/services.md)",
    )
    p.add_argument(
        "--no-learner",
        dest="learn",
        action="store_false",
        help="no learner and no evaluator: the router, the replay and the actors only (the expert acts)",
    )
    p.set_defaults(func=_up)


def _up(args: argparse.Namespace) -> int:
    from services.launcher.main import up

    return up(UpConfig.from_args(args), minutes=args.minutes)
