"""Argument types and options shared by the `instructionet` commands: bounded integers, dataset choice."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from common.env.scenes import SceneSource

_GIVE = "--dataset NAME (generated) or --path FILE.json (stored: a dataset JSON or its directory)"


def at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer >= low (and <= high), refused with a message naming the bounds."""

    def parse(text: str) -> int:
        value = int(text)  # a ValueError is argparse's "invalid int value: 'x'"
        if value < low or (high is not None and value > high):
            bounds = f">= {low}" if high is None else f"in {low}..{high}"
            raise argparse.ArgumentTypeError(f"must be an integer {bounds}, got {value}")
        return value

    parse.__name__ = "int"  # the type name argparse puts in that message
    return parse


def add_dataset_options(
    parser: argparse.ArgumentParser, positional: str | None = None, seed_flag: str = "--seed"
) -> None:
    """--dataset NAME | --path FILE, and the seed of a named one.

    Args:
        positional: "path" or "name": the old positional form a command keeps, or None.
        seed_flag: the flag of the generated dataset's seed (a command whose --seed means something
            else names it --dataset-seed).
    """
    if positional == "path":
        parser.add_argument("dataset_path", nargs="?", type=Path, metavar="PATH", help="same as --path")
    elif positional == "name":
        parser.add_argument("dataset_name", nargs="?", metavar="NAME", help="same as --dataset")
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--dataset", metavar="NAME", help="a dataset generated on the fly: rc-2, rc-4, rc-8, rc-v"
    )
    group.add_argument(
        "--path", type=Path, metavar="FILE", help="a stored dataset: its JSON or its directory"
    )
    parser.set_defaults(dataset_seed_flag=seed_flag)
    parser.add_argument(
        seed_flag,
        dest="dataset_seed",
        type=at_least(0),
        default=None,
        help="seed of a --dataset NAME (default 0)",
    )


def dataset_choice(
    args: argparse.Namespace, default: str | None = None
) -> tuple[str | None, Path | None, int]:
    """(name, path, seed) of the dataset the options give, exactly one of name and path set.

    `default` is the name used when neither is given. Raises DatasetError naming both options when
    they do not add up.
    """
    from common.data.registry import DATASETS
    from common.errors import DatasetError

    names = [n for n in (getattr(args, "dataset_name", None), args.dataset) if n is not None]
    paths = [p for p in (getattr(args, "dataset_path", None), args.path) if p is not None]
    if not names and not paths and default is not None:
        names = [default]
    if len(names) + len(paths) != 1:
        raise DatasetError(f"give one dataset: {_GIVE}")
    if paths:
        if args.dataset_seed is not None:
            flag = getattr(args, "dataset_seed_flag", "--seed")
            raise DatasetError(f"{flag} applies to --dataset NAME only: a stored dataset has its own seed")
        return None, paths[0], 0
    if names[0] not in DATASETS:
        raise DatasetError(
            f"unknown dataset {names[0]!r}; known datasets: {', '.join(DATASETS)} "
            "(a stored dataset goes in --path FILE.json)"
        )
    return names[0], None, args.dataset_seed or 0


def dataset_source(args: argparse.Namespace, default: str | None = None) -> SceneSource:
    """The scenes the dataset options name (see `dataset_choice`)."""
    from common.env.scenes import open_scenes

    name, path, seed = dataset_choice(args, default)
    return open_scenes(path=path) if path is not None else open_scenes(name, seed=seed)


def image_path(text: str) -> Path:
    """An argparse type: an output image path ending in .png."""
    path = Path(text)
    if path.suffix.lower() != ".png":
        raise argparse.ArgumentTypeError(f"must be a .png file, got {text!r}")
    return path


CONNECT_ENV = "INET_CONNECT"
"""Environment variable with the router endpoints (comma-separated) when --connect is not given."""

BUS_CONFIG_ENV = "INET_BUS_CONFIG"
"""Environment variable with a zenoh client config file (TLS, mutual TLS) when --bus-config is not given."""


def add_bus_options(parser: argparse.ArgumentParser) -> None:
    """--connect ENDPOINT (repeatable, default $INET_CONNECT), --bus-config FILE and --run NAME."""
    parser.add_argument(
        "--connect",
        action="append",
        default=None,
        metavar="ENDPOINT",
        help=f"router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; default ${CONNECT_ENV})",
    )
    parser.add_argument(
        "--bus-config",
        type=Path,
        default=None,
        metavar="FILE",
        help=f"zenoh client config file: TLS, mutual TLS (default ${BUS_CONFIG_ENV}; deploy/README.md)",
    )
    parser.add_argument("--run", default="default", help="the training run's name: the bus key prefix")


def add_service_options(parser: argparse.ArgumentParser, metrics_port: int) -> None:
    """--status-every SECONDS, --metrics-port PORT (this service's default) and --metrics-addr ADDR."""
    parser.add_argument("--status-every", type=float, default=10.0, help="seconds between status lines")
    parser.add_argument(
        "--metrics-port",
        type=at_least(0, 65535),
        default=metrics_port,
        help=f"Prometheus port (0: off; default {metrics_port})",
    )
    parser.add_argument(
        "--metrics-addr", default="127.0.0.1", help="address /metrics binds (0.0.0.0 in a container)"
    )


def check_service_options(args: argparse.Namespace) -> None:
    """The values add_service_options does not check by type; InstructioNetError naming the flag."""
    from common.errors import InstructioNetError

    if not args.status_every > 0:
        raise InstructioNetError(f"--status-every must be > 0, got {args.status_every}")


def run_name(args: argparse.Namespace) -> str:
    """--run, checked as a bus key chunk (InstructioNetError naming what is wrong)."""
    from common.errors import InstructioNetError
    from common.wire import topics

    try:
        return topics.name("run", args.run)
    except ValueError as exc:
        raise InstructioNetError(f"--run: {exc}") from None


def bus_config(args: argparse.Namespace) -> Path | None:
    """--bus-config, else $INET_BUS_CONFIG, else None; InstructioNetError for a missing or unusable file."""
    import os

    from common.errors import InstructioNetError

    found = args.bus_config or (Path(os.environ[BUS_CONFIG_ENV]) if os.environ.get(BUS_CONFIG_ENV) else None)
    if found is not None and not found.is_file():
        raise InstructioNetError(f"--bus-config: no such file {str(found)!r}")
    if found is not None:
        from common.wire.zenoh_bus import zenoh_config

        try:  # read once here, so that a broken file is an `error:` line before the service starts
            zenoh_config(mode="peer", config_file=found)
        except ValueError as exc:
            raise InstructioNetError(f"--bus-config: {exc}") from None
    return found


def connect_endpoints(args: argparse.Namespace) -> list[str]:
    """The endpoints to connect to: --connect, else $INET_CONNECT; InstructioNetError when neither is set."""
    import os

    from common.errors import InstructioNetError

    found = args.connect or [e.strip() for e in os.environ.get(CONNECT_ENV, "").split(",") if e.strip()]
    if not found:
        raise InstructioNetError(f"give the router with --connect tcp/HOST:7447 or {CONNECT_ENV}")
    return found


def service_logging() -> None:
    """Log lines of a service to stderr, INFO and up, with time and source (its stdout keeps status lines)."""
    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
