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
        description="Score a predicted model against a target (.ldr or .mpd, any pose and instance order).",
    )
    p.add_argument("prediction", type=Path, help="predicted model (.ldr/.mpd)")
    p.add_argument("target", type=Path, help="target model (.ldr/.mpd)")
    p.add_argument(
        "--mode",
        choices=("fixed", "paper"),
        default="fixed",
        help="paper: reproduce LTRON's F1e pair-ordering bug; fixed (default): the corrected F1e",
    )
    p.set_defaults(func=_score)


def _score(args: argparse.Namespace) -> int:
    from common.metrics.scores import score
    from common.scene.ldraw import read_scene

    prediction = read_scene(args.prediction).assembly()
    target = read_scene(args.target).assembly()
    print(json.dumps(score(prediction, target, args.mode).as_dict()))
    return 0
