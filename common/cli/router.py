"""`instructionet router`: the zenoh router every service connects to (a zenoh session in router mode)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `router` command."""
    p = subparsers.add_parser(
        "router",
        help="run the zenoh router the services connect to",
        description="A zenoh session in router mode (no zenohd binary is installable here), serving "
        "until Ctrl-C or SIGTERM. Services connect with --connect tcp/HOST:7447 or INET_CONNECT.",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help="endpoint to listen on, repeatable (default tcp/0.0.0.0:7447; tls/... with --config)",
    )
    p.add_argument(
        "--config", type=Path, default=None, help="a zenoh config file (json5): TLS, access control"
    )
    p.set_defaults(func=_router)


def _router(args: argparse.Namespace) -> int:
    from services.router.main import DEFAULT_LISTEN, run

    if args.config is not None and not args.config.is_file():
        from services.router.main import RouterError

        raise RouterError(f"--config {args.config}: no such file")
    listen = args.listen if args.listen is not None else ([] if args.config is not None else [DEFAULT_LISTEN])
    run(listen, args.config)
    return 0
