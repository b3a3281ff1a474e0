"""Dataset shards: deterministic generation into plain tar files of .mpd scenes, and random-access readers."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import itertools
import json
import multiprocessing
import operator
import os
import sys
import tarfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from common.bricks.catalog import shape_by_name
from common.data.rc import RCConfig, sample_rc_scene
from common.data.vehicles import VEHICLE_COLORS, VEHICLE_SHAPES, VehicleConfig, sample_vehicle
from common.errors import DatasetError, InstructioNetError
from common.scene.ldraw import scene_from_text, scene_to_text
from common.scene.scene import Scene

FORMAT_VERSION = 1
"""Version of the dataset JSON and shard layout; readers reject any other."""

SPLIT_IDS: dict[str, int] = {"train": 0, "test": 1, "val": 2}
"""Split name -> the id mixed into every scene's seed, so each split has its own random stream."""

_CHUNK = 32
"""Scenes per work item: small for smooth progress and balanced workers, large enough to amortise IPC."""
_HASH_BLOCK = 1 << 20


@dataclass(frozen=True)
class SceneGenerator:
    """A generator configuration and the function that samples one scene from it.

    Attributes:
        config: a frozen dataclass of generator parameters (recorded in the dataset JSON).
        sample: ``sample(config, rng) -> Scene``; must depend on nothing but its arguments, and be a
            module-level function so that spawned workers can receive it.
        shapes: catalog names the generator may use (the dataset's class labels).
        colors: LDraw colour codes the generator may use.
    """

    config: Any
    sample: Callable[[Any, np.random.Generator], Scene]
    shapes: tuple[str, ...]
    colors: tuple[int, ...]

    def describe(self) -> dict[str, Any]:
        """The config as JSON-ready data: ``{"type": class name, field: value, ...}``."""
        fields = {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self.config).items()
        }
        return {"type": type(self.config).__name__, **fields}


def _rc(bricks: int) -> Callable[[], SceneGenerator]:
    def make() -> SceneGenerator:
        cfg = RCConfig(bricks=bricks)
        return SceneGenerator(cfg, sample_rc_scene, cfg.shapes, cfg.colors)

    return make


DATASETS: dict[str, Callable[[], SceneGenerator]] = {
    "rc-2": _rc(2),
    "rc-4": _rc(4),
    "rc-8": _rc(8),
    "rc-v": lambda: SceneGenerator(VehicleConfig(), sample_vehicle, VEHICLE_SHAPES, VEHICLE_COLORS),
}
"""Known dataset names -> generator factories; add a generator with one entry here."""


def generator_for(name: str) -> SceneGenerator:
    """The generator of a named dataset.

    Raises:
        DatasetError: the name is not in DATASETS.
    """
    try:
        return DATASETS[name]()
    except KeyError:
        raise DatasetError(f"unknown dataset {name!r}; known datasets: {', '.join(DATASETS)}") from None


def split_id(split: str) -> int:
    """The seed id of a split; DatasetError for names other than train/test/val."""
    try:
        return SPLIT_IDS[split]
    except KeyError:
        raise DatasetError(f"unknown split {split!r}; known splits: {', '.join(SPLIT_IDS)}") from None


def scene_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The random generator of scene `index` of `split`: independent of shard size and worker count."""
    return np.random.default_rng([seed, split_id(split), index])


def generate_scene(generator: SceneGenerator, seed: int, split: str, index: int) -> Scene:
    """Scene `index` of `split` exactly as `write_dataset` generates it."""
    return generator.sample(generator.config, scene_rng(seed, split, index))


def member_name(name: str, split: str, index: int) -> str:
    """The tar member name of a scene: ``<name>_<split>_<index:08d>.mpd``."""
    return f"{name}_{split}_{index:08d}.mpd"


# ---------------------------------------------------------------- writer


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
        seed: dataset seed.
        shard_size: scenes per shard (the last shard of a split may hold fewer).
        progress: show a tqdm bar on stderr (only when it is a terminal).
        workers: processes generating scenes; 1 generates in this process.

    Returns:
        The path of the dataset JSON, written last and atomically: a dataset with a JSON is complete.

    Raises:
        DatasetError: unknown name or split, negative counts, no scenes, bad shard_size or workers.
    """
    gen = generator_for(name)
    for split, count in splits.items():
        split_id(split)
        if int(count) < 0:
            raise DatasetError(f"split {split!r}: count must be >= 0, got {count}")
    if sum(splits.values()) == 0:
        raise DatasetError("nothing to generate: every split count is 0")
    if shard_size < 1 or workers < 1:
        raise DatasetError(f"shard_size and workers must be >= 1, got {shard_size} and {workers}")
    out_dir = Path(out_dir)
    shard_dir = out_dir / name
    shard_dir.mkdir(parents=True, exist_ok=True)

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
            rel = f"{name}/{split}-{shard_index:06d}.tar"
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
                {"path": rel, "count": stop - start, "sha256": _sha256(path)}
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


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_HASH_BLOCK):
            digest.update(block)
    return digest.hexdigest()


# ---------------------------------------------------------------- reader


@dataclass(frozen=True)
class ShardInfo:
    """One shard as the dataset JSON lists it, with its split, absolute path and first scene index."""

    split: str
    path: Path
    count: int
    sha256: str
    start: int


class Dataset:
    """A generated dataset: random access and streaming over its scenes, and integrity checks.

    Opening reads only the JSON. The first access to a shard reads its tar headers once (seeking over
    the member data) to learn every member's offset; later accesses seek and read one member, so a
    shard is never loaded whole and random access costs one small read.

    Example:
        ds = Dataset.open("data/rc-4.json")
        scene = ds.scene("test", 0)
        for scene in ds.iter_scenes("train"): ...
    """

    def __init__(self, path: Path, doc: dict[str, Any]) -> None:
        self.path = path
        self.doc = doc
        self._shards: dict[str, list[ShardInfo]] = {}
        self._offsets: dict[Path, list[tuple[int, int]]] = {}
        totals: dict[str, int] = {}
        try:
            self.name: str = str(doc["name"])
            self.max_instances: int = int(doc["max_instances"])
            self.max_edges: int = int(doc["max_edges"])
            for split, entry in doc["splits"].items():
                shards, start = [], 0
                for s in entry["shards"]:
                    count = int(s["count"])
                    shards.append(ShardInfo(split, path.parent / s["path"], count, str(s["sha256"]), start))
                    start += count
                self._shards[split], totals[split] = shards, int(entry["count"])
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise DatasetError(f"{path}: malformed dataset JSON ({type(exc).__name__}: {exc})") from None
        for split, total in totals.items():
            if total != self.count(split):
                raise DatasetError(
                    f"{path}: split {split!r} count {total} != its shards' total {self.count(split)}"
                )

    @classmethod
    def open(cls, path: str | Path, name: str | None = None) -> Dataset:
        """Open a dataset by its JSON, or a directory holding exactly one dataset JSON (or `name`.json).

        Raises:
            DatasetError: no such file, several candidates, unreadable or malformed JSON, or an
                unsupported format_version.
        """
        path = Path(path)
        if path.is_dir():
            if name is not None:
                path = path / f"{name}.json"
            else:
                found = sorted(p for p in path.glob("*.json") if _looks_like_dataset(p))
                if len(found) != 1:
                    what = (
                        "no dataset JSON"
                        if not found
                        else f"{len(found)} dataset JSONs ({', '.join(p.name for p in found)})"
                    )
                    raise DatasetError(f"{path}: {what}; pass the JSON path or a dataset name")
                path = found[0]
        if not path.is_file():
            raise DatasetError(f"{path}: dataset JSON not found")
        try:
            doc = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise DatasetError(f"{path}: cannot read dataset JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise DatasetError(f"{path}: malformed dataset JSON (not an object)")
        version = doc.get("format_version")
        if version != FORMAT_VERSION:
            raise DatasetError(
                f"{path}: unsupported format_version {version!r} (this reader reads {FORMAT_VERSION})"
            )
        return cls(path, doc)

    @property
    def splits(self) -> tuple[str, ...]:
        """Split names, in JSON order."""
        return tuple(self._shards)

    @property
    def class_labels(self) -> dict[str, int]:
        """Shape name -> class id for the shapes the generator uses."""
        return dict(self.doc.get("class_labels", {}))

    @property
    def colors(self) -> tuple[int, ...]:
        """LDraw colour codes the generator uses."""
        return tuple(self.doc.get("colors", ()))

    def shards(self, split: str) -> list[ShardInfo]:
        """The shards of a split, in order."""
        try:
            return self._shards[split]
        except KeyError:
            raise DatasetError(
                f"{self.path}: no split {split!r}; splits: {', '.join(self._shards)}"
            ) from None

    def count(self, split: str) -> int:
        """Number of scenes in a split."""
        shards = self.shards(split)
        return shards[-1].start + shards[-1].count if shards else 0

    def scene_text(self, split: str, index: int) -> str:
        """The .mpd text of one scene (random access: one seek and one read)."""
        shard, local = self._locate(split, index)
        offset, size = self._member_offsets(shard)[local]
        try:
            with open(shard.path, "rb") as f:
                f.seek(offset)
                data = f.read(size)
        except OSError as exc:
            raise DatasetError(f"{shard.path}: cannot read shard: {exc}") from None
        if len(data) != size:
            raise DatasetError(
                f"{shard.path}: shard truncated (member {local} wants {size} bytes at {offset})"
            )
        return _decode(data, shard.path)

    def scene(self, split: str, index: int) -> Scene:
        """One scene, rebuilt from its .mpd text."""
        return self._parse(self.scene_text(split, index), split, index)

    def iter_texts(self, split: str) -> Iterator[str]:
        """Every scene's .mpd text in order, streaming each shard once from start to end."""
        for shard in self.shards(split):
            n = 0
            try:
                with tarfile.open(shard.path, "r|") as tar:
                    for member in tar:
                        self._check_member(shard, member, n)
                        f = tar.extractfile(member)
                        if f is None:
                            raise DatasetError(f"{shard.path}: member {member.name!r} is not a file")
                        yield _decode(f.read(), shard.path)
                        n += 1
            except FileNotFoundError:
                raise DatasetError(f"{shard.path}: shard missing") from None
            except (tarfile.TarError, OSError) as exc:
                raise DatasetError(f"{shard.path}: corrupt shard: {exc}") from None
            if n != shard.count:
                raise DatasetError(
                    f"{shard.path}: shard holds {n} scenes, the dataset JSON says {shard.count}"
                )

    def iter_scenes(self, split: str) -> Iterator[Scene]:
        """Every scene of a split in order (streaming; see iter_texts)."""
        for index, text in enumerate(self.iter_texts(split)):
            yield self._parse(text, split, index)

    def verify(self) -> None:
        """Check every shard's sha256 against the dataset JSON; DatasetError on the first mismatch."""
        for split in self.splits:
            for shard in self.shards(split):
                if not shard.path.is_file():
                    raise DatasetError(f"{shard.path}: shard missing")
                actual = _sha256(shard.path)
                if actual != shard.sha256:
                    raise DatasetError(
                        f"{shard.path}: sha256 mismatch (file {actual}, dataset JSON {shard.sha256})"
                    )

    def summary(self) -> dict[str, Any]:
        """A JSON-ready overview: name, path, generator, seed, per-split counts and shard counts, maxima."""
        return {
            "name": self.name,
            "path": str(self.path),
            "format_version": self.doc["format_version"],
            "generator": self.doc.get("generator"),
            "seed": self.doc.get("seed"),
            "splits": {s: {"count": self.count(s), "shards": len(self.shards(s))} for s in self.splits},
            "max_instances": self.max_instances,
            "max_edges": self.max_edges,
            "class_labels": self.class_labels,
            "colors": list(self.colors),
        }

    def _locate(self, split: str, index: int) -> tuple[ShardInfo, int]:
        shards = self.shards(split)
        index = operator.index(index)
        count = self.count(split)
        if not 0 <= index < count:
            raise DatasetError(
                f"{self.path}: index {index} out of range for split {split!r} ({count} scenes)"
            )
        starts = [s.start for s in shards]
        shard = shards[int(np.searchsorted(starts, index, side="right")) - 1]
        return shard, index - shard.start

    def _member_offsets(self, shard: ShardInfo) -> list[tuple[int, int]]:
        """(data offset, size) of every member, from the tar headers only; cached per shard."""
        cached = self._offsets.get(shard.path)
        if cached is not None:
            return cached
        offsets = []
        try:
            # Non-stream mode on a real file: tarfile reads each header and seeks past the data.
            with tarfile.open(shard.path, "r:") as tar:
                for n, member in enumerate(tar):
                    self._check_member(shard, member, n)
                    offsets.append((member.offset_data, member.size))
        except FileNotFoundError:
            raise DatasetError(f"{shard.path}: shard missing") from None
        except (tarfile.TarError, OSError) as exc:
            raise DatasetError(f"{shard.path}: corrupt shard: {exc}") from None
        if len(offsets) != shard.count:
            raise DatasetError(
                f"{shard.path}: shard holds {len(offsets)} scenes, the dataset JSON says {shard.count}"
            )
        self._offsets[shard.path] = offsets
        return offsets

    def _check_member(self, shard: ShardInfo, member: tarfile.TarInfo, n: int) -> None:
        expected = member_name(self.name, shard.split, shard.start + n)
        if member.name != expected or not member.isfile():
            raise DatasetError(f"{shard.path}: member {n} is {member.name!r}, expected the file {expected!r}")

    def _parse(self, text: str, split: str, index: int) -> Scene:
        source = f"{self.path.parent / self.name}/{member_name(self.name, split, index)}"
        try:
            return scene_from_text(text, source)
        except InstructioNetError as exc:
            raise DatasetError(f"corrupt scene: {exc}") from exc


def _decode(data: bytes, path: Path) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(f"{path}: corrupt shard member (not UTF-8: {exc})") from None


def _looks_like_dataset(path: Path) -> bool:
    """True for a JSON object with the dataset keys; cheap enough to run over a directory's JSONs."""
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(doc, dict) and "splits" in doc and "format_version" in doc
