"""`instructionet up`: the embedded default, every service as a process on 127.0.0.1, one run directory."""

from __future__ import annotations

import argparse
from pathlib import Path

from common.cli.args import at_least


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
    p.add_argument("--preset", default="rc2-cpu", help="training preset (default rc2-cpu: tiny model, CPU)")
    p.add_argument("--actors", type=at_least(1, 64), default=1, help="actor processes (default 1)")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<run>)")
    p.add_argument("--run", default="up", help="the run's name: the bus key prefix (default up)")
    p.add_argument(
        "--minutes", type=_non_negative, default=None, help="stop after this long (default: Ctrl-C)"
    )
    p.add_argument("--router-port", type=at_least(1, 65535), default=7447, help="router port (default 7447)")
    p.add_argument(
        "--metrics-base",
        type=at_least(1, 65000),
        default=9102,
        help="replay's metrics port; learner, evaluator, actors take the next ones (default 9102)",
    )
    p.add_argument("--envs", type=at_least(1, 1024), default=None, help="envs per actor (default: preset's)")
    p.add_argument("--alpha", type=_fraction, default=None, help="the expert's share (default: preset's)")
    p.add_argument(
        "--samples-per-insert",
        type=_non_negative,
        default=None,
        help="the replay's rate limit (default: the preset's; 0: off, actors run free)",
    )
    p.add_argument("--min-size", type=at_least(1), default=1024, help="transitions before the first sample")
    p.add_argument("--publish-every", type=at_least(1), default=50, help="learner steps per weight version")
    p.add_argument("--eval-every", type=at_least(1), default=1, help="weight versions between evaluations")
    p.add_argument("--eval-episodes", type=at_least(1), default=5, help="test episodes per evaluation")
    p.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"), help="the learner's device")
    p.add_argument("--seed", type=at_least(0), default=0, help="actor i acts with seed SEED+i")
    p.set_defaults(func=_up)


def _up(args: argparse.Namespace) -> int:
    from common.cli.args import run_name
    from services.launcher.main import up
    from services.launcher.plan import UpConfig

    name = run_name(args)
    config = UpConfig(
        preset=args.preset,
        actors=args.actors,
        out=args.out or Path("runs") / name,
        run=name,
        router_port=args.router_port,
        metrics_base=args.metrics_base,
        envs=args.envs,
        alpha=args.alpha,
        samples_per_insert=args.samples_per_insert,
        min_size=args.min_size,
        publish_every=args.publish_every,
        eval_every=args.eval_every,
        eval_episodes=args.eval_episodes,
        device=args.device,
        seed=args.seed,
    )
    return up(config, minutes=args.minutes)
