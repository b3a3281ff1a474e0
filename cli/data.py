"""The `data` (make, info, export, show) and `demo` commands of `instructionet`."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

from cli.args import add_dataset_options, at_least, dataset_source

if TYPE_CHECKING:
    from common.data.reader import Dataset
    from common.env.scenes import SceneSource

DEMO_SPLITS = {"train": 64, "test": 16}
DEMO_EXPORTS = 4


def _check_out_dir(out: Path) -> None:
    from common.errors import DatasetError

    if out.exists() and not out.is_dir():
        raise DatasetError(f"--out {out}: exists and is not a directory")


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Register `data make|info|export|show` and `demo`."""
    data = subparsers.add_parser("data", help="generate, inspect and export datasets")
    data.set_defaults(group_parser=data)
    sub = data.add_subparsers(dest="data_command", metavar="SUBCOMMAND")

    make = sub.add_parser("make", help="generate a dataset (shards + JSON)")
    make.add_argument("name", help="dataset name, e.g. rc-2, rc-4, rc-8, rc-v")
    for split, what in (("train", "train"), ("test", "test"), ("val", "validation")):
        make.add_argument(f"--{split}", type=at_least(0), default=0, metavar="N", help=f"{what} scenes")
    make.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    make.add_argument("--seed", type=at_least(0), default=0, help="dataset seed (default 0)")
    make.add_argument("--shard-size", type=at_least(1), default=1000, metavar="K", help="scenes per shard")
    make.add_argument("--workers", type=at_least(1), default=1, metavar="W", help="generator processes")
    make.add_argument("--no-progress", action="store_true", help="no progress bar")
    make.set_defaults(func=_make)

    info = sub.add_parser("info", help="print a dataset's summary as JSON")
    add_dataset_options(info, "path")
    info.add_argument("--verify", action="store_true", help="also check every shard's sha256 (--path)")
    info.set_defaults(func=_info)

    export = sub.add_parser("export", help="write scenes as individual LDraw files")
    add_dataset_options(export, "path")
    export.add_argument("--split", default="test", help="split to read (default test)")
    export.add_argument("--start", type=at_least(0), default=0, help="first scene index (default 0)")
    export.add_argument("--count", type=at_least(1), default=4, help="number of scenes (default 4)")
    export.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    export.add_argument("--format", choices=("mpd", "ldr"), default="mpd", help="file kind (default mpd)")
    export.set_defaults(func=_export)

    show = sub.add_parser("show", help="render scenes into one PNG picture grid")
    add_dataset_options(show, "name")
    show.add_argument("--count", type=at_least(1), default=16, help="number of scenes (default 16)")
    show.add_argument("--out", type=Path, required=True, metavar="PNG", help="output image (.png)")
    show.add_argument("--split", default="train", help="split whose scenes to draw (default train)")
    show.add_argument(
        "--size", type=at_least(16), default=256, metavar="PX", help="pixels per tile (default 256)"
    )
    show.set_defaults(func=_show)

    demo = subparsers.add_parser("demo", help="small RC-4 dataset + LDraw export, printed")
    demo.add_argument(
        "--out", type=Path, default=Path("build/demo"), metavar="DIR", help="default build/demo"
    )
    demo.set_defaults(func=_demo)


def _make(args: argparse.Namespace) -> int:
    from common.data.reader import Dataset
    from common.data.writer import write_dataset
    from common.errors import DatasetError

    splits = {s: n for s, n in (("train", args.train), ("test", args.test), ("val", args.val)) if n}
    if not splits:
        raise DatasetError("nothing to generate: give --train, --test or --val a count >= 1")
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
    from common.bricks.catalog import shape_by_name
    from common.env.scenes import GENERATED_SPLIT_SIZES, GeneratedScenes, StoredScenes
    from common.errors import DatasetError

    source = dataset_source(args)
    if isinstance(source, StoredScenes):
        summary = source.dataset.summary()
        if args.verify:
            source.dataset.verify()
            summary["verified"] = True
    else:
        if args.verify:
            raise DatasetError(
                f"--verify checks stored shards: give --path FILE.json, not --dataset {source.name}"
            )
        assert isinstance(source, GeneratedScenes)
        summary = {
            "name": source.name,
            "generated": True,
            "generator": source.generator.describe(),
            "seed": source.seed,
            "splits": {s: {"count": n} for s, n in GENERATED_SPLIT_SIZES.items()},
            "class_labels": {s: shape_by_name(s).class_id for s in source.shapes},
            "colors": list(source.colors),
        }
    print(json.dumps(summary, indent=2))
    return 0


def _export_scenes(
    source: SceneSource, split: str, start: int, count: int, out: Path, fmt: str
) -> list[Path]:
    from common.data.layout import member_name
    from common.errors import DatasetError
    from common.scene.ldraw import write_scene

    total = source.count(split)
    if start + count > total:
        raise DatasetError(
            f"cannot export scenes {start}..{start + count - 1} of split {split!r} of {source.name}: "
            f"it has {total} scenes" + (f" (0..{total - 1})" if total else "")
        )
    _check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for index in range(start, start + count):
        stem = member_name(source.name, split, index).removesuffix(".mpd")
        path = out / f"{stem}.{fmt}"
        write_scene(source.scene(split, index), path)
        paths.append(path)
    return paths


def _export(args: argparse.Namespace) -> int:
    for path in _export_scenes(
        dataset_source(args), args.split, args.start, args.count, args.out, args.format
    ):
        print(path)
    return 0


def _show(args: argparse.Namespace) -> int:
    """Render scenes 0..count-1 of a split with the default camera, tiled into a near-square grid."""
    import numpy as np
    from PIL import Image

    from common.env.scenes import GeneratedScenes
    from common.errors import DatasetError
    from common.render.camera import Camera
    from common.render.renderer import render_view

    if args.out.suffix.lower() != ".png" or args.out.is_dir():
        raise DatasetError(f"--out {args.out}: give the path of a .png file")
    source = dataset_source(args)
    total = source.count(args.split)
    if args.count > total:
        raise DatasetError(f"--count {args.count}: split {args.split!r} of {source.name} has {total} scenes")
    cols = int(np.ceil(np.sqrt(args.count)))
    grid = np.full((-(-args.count // cols) * args.size, cols * args.size, 3), 255, dtype=np.uint8)
    for i in range(args.count):
        scene = source.scene(args.split, i)
        r, c = divmod(i, cols)
        view = render_view(scene, Camera.for_scene(scene, args.size, args.size), size=args.size)
        grid[r * args.size : (r + 1) * args.size, c * args.size : (c + 1) * args.size] = view
    args.out.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(grid).save(args.out)
    height, width = grid.shape[:2]
    seed = f" (seed {source.seed})" if isinstance(source, GeneratedScenes) else ""
    print(f"{args.out}: {args.count} {source.name} {args.split} scenes{seed}, {width}x{height} px")
    return 0


def _demo(args: argparse.Namespace) -> int:
    from common.bricks.colors import color
    from common.data.reader import Dataset
    from common.data.writer import write_dataset
    from common.env.scenes import open_scenes
    from common.scene.ldraw import read_scene

    start = time.perf_counter()
    path = write_dataset("rc-4", args.out, DEMO_SPLITS, seed=0, shard_size=1000, progress=False)
    _print_made(Dataset.open(path), time.perf_counter() - start)
    files = _export_scenes(open_scenes(path=path), "test", 0, DEMO_EXPORTS, args.out / "ldraw", "ldr")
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
