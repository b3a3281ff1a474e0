"""The `data` (make, info, export) and `demo` commands of `instructionet`."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from common.data.reader import Dataset

DEMO_SPLITS = {"train": 64, "test": 16}
DEMO_EXPORTS = 4


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register `data make|info|export` and `demo`."""
    data = subparsers.add_parser("data", help="generate, inspect and export datasets")
    data.set_defaults(group_parser=data)
    sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")

    make = sub.add_parser("make", help="generate a dataset (shards + JSON)")
    make.add_argument("name", help="dataset name, e.g. rc-2, rc-4, rc-8")
    make.add_argument("--train", type=int, default=0, metavar="N", help="train scenes")
    make.add_argument("--test", type=int, default=0, metavar="N", help="test scenes")
    make.add_argument("--val", type=int, default=0, metavar="N", help="validation scenes")
    make.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    make.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    make.add_argument("--shard-size", type=int, default=1000, metavar="K", help="scenes per shard")
    make.add_argument("--workers", type=int, default=1, metavar="W", help="generator processes")
    make.add_argument("--no-progress", action="store_true", help="no progress bar")
    make.set_defaults(func=_make)

    info = sub.add_parser("info", help="print a dataset's summary as JSON")
    info.add_argument("dataset", type=Path, help="dataset JSON, or a directory holding one")
    info.add_argument("--verify", action="store_true", help="also check every shard's sha256")
    info.set_defaults(func=_info)

    export = sub.add_parser("export", help="write scenes as individual LDraw files")
    export.add_argument("dataset", type=Path, help="dataset JSON, or a directory holding one")
    export.add_argument("--split", default="test", help="split to read (default test)")
    export.add_argument("--start", type=int, default=0, help="first scene index (default 0)")
    export.add_argument("--count", type=int, default=4, help="number of scenes (default 4)")
    export.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    export.add_argument("--format", choices=("mpd", "ldr"), default="mpd", help="file kind (default mpd)")
    export.set_defaults(func=_export)

    show = sub.add_parser("show", help="render generated scenes into one PNG picture grid")
    show.add_argument("name", help="dataset name, e.g. rc-v (scenes as `data make` generates them)")
    show.add_argument("--count", type=int, default=16, help="number of scenes (default 16)")
    show.add_argument("--out", type=Path, required=True, metavar="PNG", help="output image")
    show.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    show.add_argument("--split", default="train", help="split whose scenes to draw (default train)")
    show.add_argument("--size", type=int, default=256, metavar="PX", help="pixels per tile (default 256)")
    show.set_defaults(func=_show)

    demo = subparsers.add_parser("demo", help="small RC-4 dataset + LDraw export, printed")
    demo.add_argument(
        "--out", type=Path, default=Path("build/demo"), metavar="DIR", help="default build/demo"
    )
    demo.set_defaults(func=_demo)


def _make(args: argparse.Namespace) -> int:
    from common.data.reader import Dataset
    from common.data.writer import write_dataset

    splits = {s: n for s, n in (("train", args.train), ("test", args.test), ("val", args.val)) if n}
    start = time.perf_counter()
    path = write_dataset(
        args.name,
        args.out,
        splits,
        seed=args.seed,
        shard_size=args.shard_size,
        progress=not args.no_progress,
        workers=args.workers,
    )
    seconds = time.perf_counter() - start
    _print_made(Dataset.open(path), seconds)
    return 0


def _print_made(ds: Dataset, seconds: float) -> None:
    total = sum(ds.count(s) for s in ds.splits)
    print(f"dataset {ds.name}: {ds.path}")
    for split in ds.splits:
        n = len(ds.shards(split))
        print(f"  {split}: {ds.count(split)} scenes in {n} shard{'' if n == 1 else 's'}")
    print(f"  max instances {ds.max_instances}, max edges {ds.max_edges}")
    print(f"  {total} scenes in {seconds:.2f} s ({total / max(seconds, 1e-9):.1f} scenes/s)")


def _info(args: argparse.Namespace) -> int:
    from common.data.reader import Dataset

    ds = Dataset.open(args.dataset)
    summary = ds.summary()
    if args.verify:
        ds.verify()
        summary["verified"] = True
    print(json.dumps(summary, indent=2))
    return 0


def _export_scenes(ds_path: Path, split: str, start: int, count: int, out: Path, fmt: str) -> list[Path]:
    from common.data.layout import member_name
    from common.data.reader import Dataset
    from common.errors import DatasetError
    from common.scene.ldraw import write_scene

    ds = Dataset.open(ds_path)
    if count < 0 or start < 0 or start + count > ds.count(split):
        raise DatasetError(
            f"cannot export scenes {start}..{start + count - 1} of split {split!r}: it has {ds.count(split)}"
        )
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for index in range(start, start + count):
        stem = member_name(ds.name, split, index).removesuffix(".mpd")
        path = out / f"{stem}.{fmt}"
        write_scene(ds.scene(split, index), path)
        paths.append(path)
    return paths


def _export(args: argparse.Namespace) -> int:
    for path in _export_scenes(args.dataset, args.split, args.start, args.count, args.out, args.format):
        print(path)
    return 0


def _show(args: argparse.Namespace) -> int:
    """Render scenes 0..count-1 of a split with the default camera, tiled into a near-square grid."""
    import numpy as np
    from PIL import Image

    from common.data.registry import generate_scene, generator_for
    from common.errors import DatasetError
    from common.render.camera import Camera
    from common.render.renderer import render_view

    if args.count < 1 or args.size < 16:
        raise DatasetError(f"need --count >= 1 and --size >= 16, got {args.count} and {args.size}")
    gen, cols = generator_for(args.name), int(np.ceil(np.sqrt(args.count)))
    grid = np.full((-(-args.count // cols) * args.size, cols * args.size, 3), 255, dtype=np.uint8)
    for i in range(args.count):
        scene = generate_scene(gen, args.seed, args.split, i)
        r, c = divmod(i, cols)
        view = render_view(scene, Camera.for_scene(scene, args.size, args.size), size=args.size)
        grid[r * args.size : (r + 1) * args.size, c * args.size : (c + 1) * args.size] = view
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(grid).save(args.out)
    height, width = grid.shape[:2]
    print(f"{args.out}: {args.count} {args.name} {args.split} scenes (seed {args.seed}), {width}x{height} px")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from common.bricks.colors import color
    from common.data.reader import Dataset
    from common.data.writer import write_dataset
    from common.scene.ldraw import read_scene

    start = time.perf_counter()
    path = write_dataset("rc-4", args.out, DEMO_SPLITS, seed=0, shard_size=1000, progress=False)
    _print_made(Dataset.open(path), time.perf_counter() - start)
    files = _export_scenes(path, "test", 0, DEMO_EXPORTS, args.out / "ldraw", "ldr")
    print(f"exported {len(files)} test scenes as LDraw (open them in LeoCAD, LDView or BrickLink Studio):")
    for file in files:
        print(f"  {file}")
        for inst in read_scene(file).instances():
            x, y, z = (float(v) for v in inst.pose[:3, 3])
            print(
                f"    {inst.shape.ldraw_part + '.dat':<10} {color(inst.color).name:<12} "
                f"({x:g}, {y:g}, {z:g}) LDU, +Y up  {inst.shape.description}"
            )
    return 0
