"""Dataset writer: scenes generated in chunks (in this process or spawned workers) into tar shards + JSON."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import multiprocessing
import os
import sys
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tqdm import tqdm

from common.bricks.catalog import shape_by_name
from common.data.layout import FORMAT_VERSION, member_name, sha256_file, shard_path
from common.data.registry import SceneGenerator, check_seed, generate_scene, generator_for, split_id
from common.errors import DatasetError
from common.scene.ldraw import scene_to_text

_CHUNK = 32
"""Scenes per work item: small for smooth progress and balanced workers, large enough to amortise IPC."""


@dataclass(frozen=True)
class _Chunk:
    name: str
    generator: SceneGenerator
    seed: int
    split: str
    start: int
    stop: int


def _generate_chunk(chunk: _Chunk) -> list[tuple[bytes, int, int]]:
    """(mpd bytes, instances, edges) per scene of the chunk; runs in the parent or a spawned worker."""
    out = []
    for index in range(chunk.start, chunk.stop):
        scene = generate_scene(chunk.generator, chunk.seed, chunk.split, index)
        stem = member_name(chunk.name, chunk.split, index).removesuffix(".mpd")
        text = scene_to_text(scene, name=stem, kind="mpd")
        out.append((text.encode("utf-8"), len(scene), len(scene.edges())))
    return out


def _tar_member(name: str, size: int) -> tarfile.TarInfo:
    # Fixed metadata: the shard bytes depend only on the scenes, never on who wrote them or when.
    info = tarfile.TarInfo(name)
    info.size, info.mtime, info.mode = size, 0, 0o644
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    return info


def _chunks(name: str, gen: SceneGenerator, seed: int, split: str, start: int, stop: int) -> list[_Chunk]:
    return [_Chunk(name, gen, seed, split, a, min(a + _CHUNK, stop)) for a in range(start, stop, _CHUNK)]


@contextlib.contextmanager
def _chunk_results(chunks: list[_Chunk], workers: int) -> Iterator[Iterator[list[tuple[bytes, int, int]]]]:
    """Chunk results in chunk order, from this process (workers=1) or a pool of spawned workers."""
    if workers == 1 or len(chunks) <= 1:
        yield map(_generate_chunk, chunks)
        return
    # spawn, not fork: a forked child would inherit the parent's threads and (later) GL/zenoh state.
    pool = multiprocessing.get_context("spawn").Pool(min(workers, len(chunks)))
    try:
        # imap keeps chunk order, so a shard is the same whichever worker made which chunk.
        yield pool.imap(_generate_chunk, chunks)
    except BaseException:
        pool.terminate()
        raise
    else:
        pool.close()
    finally:
        pool.join()


def _check_arguments(
    name: str, out_dir: Path, splits: dict[str, int], seed: int, shard_size: int, workers: int
) -> SceneGenerator:
    """The generator of `name`, after every argument is checked: bad input creates nothing."""
    gen = generator_for(name)
    for split, count in splits.items():
        split_id(split)
        if int(count) < 0:
            raise DatasetError(f"split {split!r}: count must be >= 0, got {count}")
    if sum(splits.values()) == 0:
        raise DatasetError("nothing to generate: every split count is 0")
    check_seed(seed)
    if shard_size < 1 or workers < 1:
        raise DatasetError(f"shard_size and workers must be >= 1, got {shard_size} and {workers}")
    shard_dir = out_dir / name
    existing = next(p for p in (shard_dir, *shard_dir.parents) if p.exists())
    if not existing.is_dir():
        raise DatasetError(f"{existing}: exists and is not a directory (wanted {shard_dir} for the shards)")
    return gen


def write_dataset(
    name: str,
    out_dir: Path,
    splits: dict[str, int],
    seed: int = 0,
    shard_size: int = 1000,
    progress: bool = True,
    workers: int = 1,
) -> Path:
    """Generate a dataset: ``out_dir/<name>.json`` plus shards ``out_dir/<name>/<split>-NNNNNN.tar``.

    Scene i of split s is drawn from ``default_rng([seed, SPLIT_IDS[s], i])``: the same seed gives
    byte-identical files for any worker count, and a scene's text does not depend on shard_size.

    Args:
        name: a key of DATASETS, e.g. "rc-4".
        out_dir: directory for the JSON and the shard folder (created if missing).
        splits: split name -> number of scenes, e.g. {"train": 50000, "test": 1000}.
        seed: dataset seed (>= 0).
        shard_size: scenes per shard (the last shard of a split may hold fewer).
        progress: show a tqdm bar on stderr (only when it is a terminal).
        workers: processes generating scenes; 1 generates in this process.

    Returns:
        The path of the dataset JSON, written last and atomically: a dataset with a JSON is complete.

    Raises:
        DatasetError: unknown name or split, negative counts, no scenes, a negative seed, bad
            shard_size or workers, or an output path that is a file; nothing is created then.
    """
    out_dir = Path(out_dir)
    gen = _check_arguments(name, out_dir, splits, seed, shard_size, workers)
    (out_dir / name).mkdir(parents=True, exist_ok=True)

    # One ordered stream of chunks over every shard of every split keeps the workers busy across shards.
    plan = [
        (split, shard_index, start, min(start + shard_size, count))
        for split, count in splits.items()
        for shard_index, start in enumerate(range(0, count, shard_size))
    ]
    chunks = [c for split, _, start, stop in plan for c in _chunks(name, gen, seed, split, start, stop)]
    split_entries: dict[str, Any] = {split: {"count": count, "shards": []} for split, count in splits.items()}
    max_instances = max_edges = 0
    bar = tqdm(
        total=sum(splits.values()),
        desc=f"generating {name}",
        unit="scene",
        disable=not progress or not sys.stderr.isatty(),
    )
    with bar, _chunk_results(chunks, workers) as results:
        for split, shard_index, start, stop in plan:
            rel = shard_path(name, split, shard_index)
            path = out_dir / rel
            tmp = path.with_name(path.name + ".tmp")
            scenes = itertools.chain.from_iterable(itertools.islice(results, -(-(stop - start) // _CHUNK)))
            try:
                with tarfile.open(tmp, "w", format=tarfile.USTAR_FORMAT) as tar:
                    for index, (data, n_inst, n_edges) in enumerate(scenes, start):
                        tar.addfile(_tar_member(member_name(name, split, index), len(data)), io.BytesIO(data))
                        max_instances, max_edges = max(max_instances, n_inst), max(max_edges, n_edges)
                        bar.update(1)
            except BaseException:
                tmp.unlink(missing_ok=True)  # no half-written shard is left behind
                raise
            os.replace(tmp, path)
            split_entries[split]["shards"].append(
                {
                    "path": rel,
                    "count": stop - start,
                    "bytes": path.stat().st_size,
                    "sha256": sha256_file(path),
                }
            )

    doc = {
        "name": name,
        "format_version": FORMAT_VERSION,
        "generator": gen.describe(),
        "seed": seed,
        "splits": split_entries,
        "max_instances": max_instances,
        "max_edges": max_edges,
        "class_labels": {s: shape_by_name(s).class_id for s in gen.shapes},
        "colors": list(gen.colors),
    }
    json_path = out_dir / f"{name}.json"
    tmp_json = json_path.with_name(json_path.name + ".tmp")
    tmp_json.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp_json, json_path)
    return json_path
