"""`instructionet env ...`: look at the environment (a picture of a scene, its snap maps and a big view)."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from cli.args import add_dataset_options, at_least, dataset_choice, image_path

PANEL = 384


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `env` group: `env show`."""
    group = subparsers.add_parser("env", help="inspect the Break-and-Make environment")
    group.set_defaults(group_parser=group)
    sub = group.add_subparsers(dest="env_command", metavar="SUBCOMMAND")
    show = sub.add_parser("show", help="write the observation, both snap maps and a big view side by side")
    add_dataset_options(show, seed_flag="--dataset-seed")
    show.add_argument("--split", default="test", choices=("train", "test", "val"))
    show.add_argument("--seed", type=at_least(0), default=0, help="reset seed (picks the scene)")
    show.add_argument(
        "--index", type=at_least(0), default=None, help="scene index (overrides the seed's pick)"
    )
    show.add_argument(
        "--size", type=at_least(16, 2048), default=128, help="observation size in pixels (16..2048)"
    )
    show.add_argument("--out", type=image_path, default=Path("scene.png"), help="output .png")
    show.set_defaults(func=_show)


def false_color(snap_map: np.ndarray) -> np.ndarray:
    """(H, W, 2) (instance, snap) map -> (H, W, 3) uint8: a distinct hue per pair, black background."""
    key = snap_map[..., 0].astype(np.uint64) * 7919 + snap_map[..., 1].astype(np.uint64) * 104729
    rgb = np.stack([(key * m) % 200 + 55 for m in (2654435761, 40503, 9973)], axis=-1).astype(np.uint8)
    rgb[snap_map[..., 0] == 0] = 0
    return rgb


def _panel(image: np.ndarray, title: str) -> Image.Image:
    tile = Image.fromarray(image).resize((PANEL, PANEL), Image.Resampling.NEAREST)
    canvas = Image.new("RGB", (PANEL, PANEL + 22), (255, 255, 255))
    canvas.paste(tile, (0, 22))
    ImageDraw.Draw(canvas).text((6, 5), title, fill=(0, 0, 0))
    return canvas


def _show(args: argparse.Namespace) -> int:
    from common.env.break_and_make import BreakAndMakeEnv
    from common.render.renderer import render_view

    name, path, seed = dataset_choice(args, default="rc-4")
    source = {"dataset_path": str(path)} if path is not None else {"dataset": name, "dataset_seed": seed}
    env = BreakAndMakeEnv(split=args.split, image_size=args.size, snap_maps=True, **source)
    try:
        options = None if args.index is None else {"index": args.index}
        obs, info = env.reset(seed=args.seed, options=options)
        big = render_view(env.scene, env.camera, size=PANEL)
        panels = [
            _panel(obs["image"], f"observation {args.size}x{args.size}"),
            _panel(false_color(obs["pos_snaps"]), "stud (+) snap map"),
            _panel(false_color(obs["neg_snaps"]), "anti-stud (-) snap map"),
            _panel(big, f"view for people ({PANEL}x{PANEL})"),
        ]
    finally:
        env.close()
    sheet = Image.new("RGB", (PANEL * len(panels) + 8 * (len(panels) - 1), PANEL + 22), (255, 255, 255))
    for i, panel in enumerate(panels):
        sheet.paste(panel, (i * (PANEL + 8), 0))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(args.out)
    where = f"{env.scenes.name}/{args.split} scene {info['scene_index']} ({len(env.scene)} bricks)"
    print(f"{args.out}: {where}, {sheet.size[0]}x{sheet.size[1]} pixels")
    return 0
