"""Argument types and options shared by the `instructionet` commands: bounded integers, dataset choice.

The bounded integers (`at_least`) and the services' bus options (`connect_endpoints` and the rest) are
`services.config`'s, where the service configs that use them live; they are importable from here too.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from services.config import at_least, connect_endpoints

__all__ = [
    "add_dataset_options",
    "at_least",
    "connect_endpoints",
    "dataset_choice",
    "dataset_source",
    "image_path",
    "service_logging",
]

if TYPE_CHECKING:
    from common.env.scenes import SceneSource

_GIVE = "--dataset NAME (generated) or --path FILE.json (stored: a dataset JSON or its directory)"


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


def service_logging() -> None:
    """Log lines of a service to stderr, INFO and up, with time and source (its stdout keeps status lines)."""
    import logging

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
