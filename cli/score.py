"""`instructionet score PREDICTION TARGET`: the paper's four metrics for two LDraw files, as JSON."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `score` command."""
    p = subparsers.add_parser(
        "score",
        help="F1b, F1e, F1a and AED of a predicted LDraw model against a target",
        description=(
            "Score a predicted model against a target (.ldr or .mpd, any pose and instance order). "
            "Models of up to 10,000 parts and 4 MiB are accepted."
        ),
    )
    p.add_argument("prediction", type=Path, help="predicted model (.ldr/.mpd)")
    p.add_argument("target", type=Path, help="target model (.ldr/.mpd)")
    p.add_argument(
        "--mode",
        choices=("fixed", "paper"),
        default="fixed",
        help="paper: LTRON's metric rules, to compare with published numbers; fixed (default): corrected",
    )
    p.set_defaults(func=_score)


def _score(args: argparse.Namespace) -> int:
    from common.metrics.scores import score
    from common.scene.ldraw import read_assembly

    # read_assembly builds no collision geometry and refuses files beyond its limits.
    prediction = read_assembly(args.prediction)
    target = read_assembly(args.target)
    print(json.dumps(score(prediction, target, args.mode).as_dict()))
    return 0
