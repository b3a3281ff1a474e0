"""The `instructionet learner` command: the learner service (services/learner)."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.args import at_least
from common.wire.topics import MAX_SHARDS
from services.config import DEVICES, BusConfig, ServiceConfig
from services.learner.config import LearnerConfig

_D = LearnerConfig  # the defaults


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `learner` command."""
    p = subparsers.add_parser(
        "learner",
        help="run the learner service: train on replay samples, publish versioned weights",
        description="The learner service (docs/services.md): pulls sample batches from the replay, trains "
        "the preset's policy, publishes its weights every --publish-every steps, answers late joiners, and "
        "checkpoints in --dir (a restart resumes it, versions never go down).",
    )
    BusConfig.add_arguments(p)
    p.add_argument(
        "--preset", default=_D.preset, help=f"training preset, common/train/config.py (default {_D.preset})"
    )
    p.add_argument("--dir", type=Path, required=True, help="folder of the checkpoint (a restart resumes it)")
    p.add_argument("--device", choices=DEVICES, default=_D.device, help="auto: CUDA if there is one")
    p.add_argument(
        "--publish-every",
        type=at_least(1),
        default=_D.publish_every,
        help=f"train steps between weight versions ({_D.publish_every})",
    )
    p.add_argument(
        "--checkpoint-every",
        type=at_least(1),
        default=_D.checkpoint_every,
        help=f"train steps between checkpoints ({_D.checkpoint_every})",
    )
    p.add_argument(
        "--batch-size",
        type=at_least(1),
        default=_D.batch_size,
        help="transitions per step (default: the preset's)",
    )
    p.add_argument("--name", default=_D.name, help="this instance's name")
    ServiceConfig.add_arguments(p, _D.service)
    p.add_argument(
        "--threads",
        type=at_least(1),
        default=_D.threads,
        help=f"torch CPU threads (default {_D.threads}: more oversubscribe shared cores; raise it on a box "
        "of its own)",
    )
    p.add_argument(
        "--compile",
        action="store_true",
        help="compile the training forward with torch.compile (off by default; docs/gpu.md)",
    )
    p.add_argument(
        "--replay-shards",
        type=at_least(1, MAX_SHARDS),
        default=_D.replay_shards,
        metavar="N",
        help="the run's replay shards: each step asks all of them, a share of the batch each "
        f"(default {_D.replay_shards})",
    )
    p.set_defaults(func=_learner)


def _learner(args: argparse.Namespace) -> int:
    from services.learner.main import run

    run(LearnerConfig.from_args(args))
    return 0
