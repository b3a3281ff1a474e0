"""`instructionet evaluator`: the learner's policy versions on held-out test episodes, over the bus."""

from __future__ import annotations

import argparse
from pathlib import Path

from cli.args import at_least, service_logging
from services.config import DEVICES, BusConfig, ServiceConfig
from services.evaluator.config import EvaluatorConfig

_D = EvaluatorConfig  # the defaults


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `evaluator` command."""
    p = subparsers.add_parser(
        "evaluator",
        help="run the evaluator: every V policy versions, test episodes, F1b/F1e/F1a/AED, MCAP logs",
        description="The evaluator (docs/services.md): follows the learner's weights and evaluates every "
        "--every V-th version with the policy alone on test scenes 0..N-1; appends each result to "
        "DIR/results.csv, logs the episodes to DIR/mcap/eval-v<version>.mcap and publishes an EvalReport.",
    )
    BusConfig.add_arguments(p)
    p.add_argument("--preset", default=_D.preset, help="training preset: dataset and env options")
    p.add_argument("--dir", type=Path, required=True, help="results.csv and mcap/ go here")
    p.add_argument(
        "--episodes",
        type=at_least(1, 100_000),
        default=_D.episodes,
        help=f"test episodes per evaluation (default {_D.episodes})",
    )
    p.add_argument(
        "--every",
        type=at_least(1),
        default=_D.every,
        help=f"evaluate every V-th policy version (default {_D.every})",
    )
    p.add_argument("--dataset", default=_D.dataset, help="evaluate on this dataset (default: the preset's)")
    acting = p.add_mutually_exclusive_group()
    acting.add_argument(
        "--argmax", dest="sample", action="store_false", help="take every head's argmax instead of sampling"
    )
    acting.add_argument(
        "--sample", dest="sample", action="store_true", help="sample every head (the default, as the paper)"
    )
    p.set_defaults(sample=_D.sample)
    p.add_argument(
        "--no-labels",
        dest="labels",
        action="store_false",
        help="no expert labels in the MCAP logs (by default the expert labels every state it sees)",
    )
    p.add_argument("--device", default=_D.device, choices=DEVICES, help="auto: cuda if any")
    p.add_argument(
        "--threads",
        type=at_least(1, 256),
        default=_D.threads,
        help=f"torch threads (default {_D.threads}: on shared CPU cores more threads were measured slower)",
    )
    p.add_argument("--name", default=_D.name, help="this instance's name")
    ServiceConfig.add_arguments(p, _D.service)
    p.set_defaults(func=_evaluator)


def _evaluator(args: argparse.Namespace) -> int:
    from services.evaluator.main import run

    config = EvaluatorConfig.from_args(args)
    service_logging()
    run(config)
    return 0
