"""`instructionet router`: the zenoh router every service connects to (a zenoh session in router mode)."""

from __future__ import annotations

import argparse
from pathlib import Path

from services.router.config import DEFAULT_LISTEN, RouterConfig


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
        default=RouterConfig.listen,
        metavar="ENDPOINT",
        help=f"endpoint to listen on, repeatable (default {DEFAULT_LISTEN}; tls/... with --config)",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=RouterConfig.config_file,
        help="a zenoh config file (json5): TLS, access control",
    )
    p.set_defaults(func=_router)


def _router(args: argparse.Namespace) -> int:
    from services.router.main import run

    run(RouterConfig.from_args(args))
    return 0
