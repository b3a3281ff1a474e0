"""`instructionet actor`: env copies and the expert acting with the learner's newest weights, over the bus."""

from __future__ import annotations

import argparse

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


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `actor` command."""
    p = subparsers.add_parser(
        "actor",
        help="run an actor: K envs and the expert, the alpha mixture, transitions to the replay",
        description="An actor (docs/services.md): steps --envs env copies with the alpha mixture of the "
        "expert and the learner's newest weights, and sends every transition, labelled by the expert, to "
        "the replay until it is acknowledged. Run as many as you like, on any box that reaches the router.",
    )
    add_bus_options(p)
    p.add_argument("--preset", default="rc2-cpu", help="training preset: dataset, env options, defaults")
    p.add_argument("--envs", type=at_least(1, 1024), default=None, help="env copies (default: the preset's)")
    p.add_argument(
        "--alpha", type=float, default=None, help="the expert's share of acting (default: preset's)"
    )
    p.add_argument(
        "--mixture",
        choices=("step", "episode"),
        default="step",
        help="one coin per action (the paper) or per episode of each env",
    )
    p.add_argument("--batch-size", type=at_least(1, 4096), default=64, help="transitions per message")
    p.add_argument(
        "--max-pending",
        type=at_least(1, 4096),
        default=8,  # services.actor.outbox.MAX_PENDING; the parser stays free of service imports
        help="unacknowledged batches before the actor waits (default 8: keeps the data fresh when the "
        "replay paces inserts to the learner)",
    )
    p.add_argument("--name", default="actor", help="this actor's name (its run id adds a random suffix)")
    p.add_argument("--seed", type=at_least(0), default=None, help="episode seed (default: a random one)")
    p.add_argument("--device", default="cpu", help="where the policy runs (cpu or cuda)")
    p.add_argument("--threads", type=at_least(1, 256), default=1, help="torch threads (default 1)")
    add_service_options(p, metrics_port=9105)
    p.set_defaults(func=_actor)


def _actor(args: argparse.Namespace) -> int:
    import secrets

    from common.errors import InstructioNetError
    from common.train.config import train_preset
    from common.wire import topics
    from services.actor.main import run

    check_service_options(args)
    config = train_preset(args.preset)
    alpha = config.alpha if args.alpha is None else args.alpha
    if not 0.0 <= alpha <= 1.0:
        raise InstructioNetError(f"--alpha must be in [0, 1], got {alpha}")
    try:
        topics.name("actor", args.name)
    except ValueError as exc:
        raise InstructioNetError(f"--name: {exc}") from None
    connect, bus = connect_endpoints(args), bus_config(args)
    service_logging()
    run(
        connect=connect,
        bus_config=bus,
        run_name=run_name(args),
        config=config,
        envs=config.envs if args.envs is None else args.envs,
        alpha=alpha,
        unit=args.mixture,
        batch_size=args.batch_size,
        max_pending=args.max_pending,
        name=args.name,
        seed=secrets.randbelow(2**31) if args.seed is None else args.seed,
        device=args.device,
        threads=args.threads,
        status_every=args.status_every,
        metrics_port=args.metrics_port,
        metrics_addr=args.metrics_addr,
    )
    return 0
