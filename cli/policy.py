"""`instructionet policy ...`: inspect the InstructioNet policy presets."""

from __future__ import annotations

import argparse
import json


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `policy` group: `policy info`."""
    group = subparsers.add_parser("policy", help="inspect the InstructioNet policy network")
    group.set_defaults(group_parser=group)
    sub = group.add_subparsers(dest="policy_command", metavar="SUBCOMMAND")
    info = sub.add_parser("info", help="a preset's sizes and parameter count, as one JSON line")
    info.add_argument("--preset", default="tiny", help="preset name: paper, small or tiny (default tiny)")
    info.set_defaults(func=_info)


def _info(args: argparse.Namespace) -> int:
    from common.policy.config import preset
    from common.policy.network import InstructioNet, parameter_count

    config = preset(args.preset)
    summary = {
        "preset": args.preset,
        "blocks": config.blocks,
        "width": config.width,
        "heads": config.heads,
        "tokens": config.tokens,
        "params": parameter_count(InstructioNet(config)),
        "taps": [block + 1 for block in config.taps],
        "dpt_channels": config.dpt_channels,
        "dense_channels": config.dense_channels,
        "config": config.as_dict(),
    }
    print(json.dumps(summary))
    return 0
