"""`instructionet actor`: env copies and the expert acting with the learner's newest weights, over the bus."""

from __future__ import annotations

import argparse

from cli.args import at_least, service_logging
from common.wire.topics import MAX_SHARDS
from services.actor.config import MIXTURES, ActorConfig
from services.config import BusConfig, ServiceConfig

_D = ActorConfig  # the defaults


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `actor` command."""
    p = subparsers.add_parser(
        "actor",
        help="run an actor: K envs and the expert, the alpha mixture, transitions to the replay",
        description="An actor (docs/services.md): steps --envs env copies with the alpha mixture of the "
        "expert and the learner's newest weights, and sends every transition, labelled by the expert, to "
        "the replay until it is acknowledged. Run as many as you like, on any box that reaches the router.",
    )
    BusConfig.add_arguments(p)
    p.add_argument("--preset", default=_D.preset, help="training preset: dataset, env options, defaults")
    p.add_argument(
        "--envs", type=at_least(1, 1024), default=_D.envs, help="env copies (default: the preset's)"
    )
    p.add_argument(
        "--alpha", type=float, default=_D.alpha, help="the expert's share of acting (default: preset's)"
    )
    p.add_argument(
        "--mixture",
        choices=MIXTURES,
        default=_D.mixture,
        help="one coin per action (the paper) or per episode of each env",
    )
    p.add_argument(
        "--batch-size", type=at_least(1, 4096), default=_D.batch_size, help="transitions per message"
    )
    p.add_argument(
        "--max-pending",
        type=at_least(1, 4096),
        default=_D.max_pending,
        help=f"unacknowledged batches before the actor waits (default {_D.max_pending}: keeps the data fresh "
        "when the replay paces inserts to the learner)",
    )
    p.add_argument("--name", default=_D.name, help="this actor's name (its run id adds a random suffix)")
    p.add_argument("--seed", type=at_least(0), default=_D.seed, help="episode seed (default: a random one)")
    p.add_argument("--device", default=_D.device, help="where the policy runs (cpu or cuda)")
    p.add_argument(
        "--threads", type=at_least(1, 256), default=_D.threads, help=f"torch threads (default {_D.threads})"
    )
    p.add_argument(
        "--replay-shards",
        type=at_least(1, MAX_SHARDS),
        default=_D.replay_shards,
        metavar="N",
        help="the run's replay shards: batches go to the one this actor's run id hashes to "
        f"(default {_D.replay_shards})",
    )
    ServiceConfig.add_arguments(p, _D.service)
    p.set_defaults(func=_actor)


def _actor(args: argparse.Namespace) -> int:
    from services.actor.main import run

    config = ActorConfig.from_args(args)
    service_logging()
    run(config)
    return 0
