"""The `instructionet` command: argparse subcommands, each group in its own module of this package."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from importlib import metadata

from common.errors import InstructioNetError
from services.signals import unclosed

COMMAND_GROUPS: tuple[str, ...] = (
    "cli.catalog",
    "cli.data",
    "cli.env",
    "cli.score",
    "cli.policy",
    "cli.train",
    "cli.router",
    "cli.keys",
    "cli.replay",
    "cli.learner",
    "cli.actor",
    "cli.up",
    "cli.episode",
    "cli.evaluator",
)
"""Modules exposing ``add_commands(subparsers)``; adding a command group is one line here."""


def _version() -> str:
    try:
        return metadata.version("instructionet")
    except metadata.PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    """The full parser, with every group in COMMAND_GROUPS registered."""
    parser = argparse.ArgumentParser(
        prog="instructionet",
        description="InstructioNet: LEGO Break-and-Make simulator, datasets, expert and training services.",
    )
    parser.add_argument("--version", action="version", version=f"instructionet {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module in COMMAND_GROUPS:
        importlib.import_module(module).add_commands(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (2 for usage and InstructioNet errors).

    Args:
        argv: arguments without the program name; None reads sys.argv.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and usage errors: return the status instead of exiting
        return exc.code if isinstance(exc.code, int) else 2
    func = getattr(args, "func", None)
    if func is None:
        # A group without its subcommand (e.g. `instructionet data`) prints that group's help.
        getattr(args, "group_parser", parser).print_help(sys.stderr)
        return 2
    try:
        return int(func(args))
    except (InstructioNetError, OSError) as exc:
        # Expected failures (bad input, missing files) are messages, not tracebacks.
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


def run() -> None:
    """The `instructionet` script: `main`, then exit with its status.

    If a zenoh session did not close within its time (`services.signals.close_within`), zenoh's exit
    hook would wait for it and hold the process after all (a core router hung at exit in a loaded
    `make test`), so the process leaves without exit hooks, its output flushed first.
    """
    code = main()
    if unclosed():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
