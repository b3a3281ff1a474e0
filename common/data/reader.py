"""Dataset reader: opens a dataset JSON, checks its shards, and reads scenes by random access or streaming."""

from __future__ import annotations

import json
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.data.layout import FORMAT_VERSION, member_name, sha256_file
from common.data.registry import check_index
from common.errors import DatasetError, InstructioNetError
from common.scene.ldraw import scene_from_text
from common.scene.scene import Scene


@dataclass(frozen=True)
class ShardInfo:
    """One shard as the dataset JSON lists it, with its split, absolute path and first scene index."""

    split: str
    path: Path
    count: int
    sha256: str
    start: int
    size: int | None = None
    """Bytes of the shard file as written; None in JSONs written before sizes were recorded."""


class Dataset:
    """A generated dataset: random access and streaming over its scenes, and integrity checks.

    Opening reads the JSON and checks that every shard file exists and has the size the JSON records
    (one stat per shard, no reading). The first access to a shard reads its tar headers once (seeking over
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
                    count, size = int(s["count"]), s.get("bytes")
                    shards.append(
                        ShardInfo(
                            split,
                            path.parent / s["path"],
                            count,
                            str(s["sha256"]),
                            start,
                            None if size is None else int(size),
                        )
                    )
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
            DatasetError: no such file, several candidates, unreadable or malformed JSON, an
                unsupported format_version, or a shard that is missing or has the wrong size.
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
                    raise DatasetError(f"{path}: {what}; open a dataset JSON by its path")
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
        dataset = cls(path, doc)
        dataset.check_files()
        return dataset

    def check_files(self) -> None:
        """Check that every shard exists and has the recorded size; cheap (one stat per shard).

        JSONs without recorded sizes get the structural check only: a tar file is a whole number of
        tar records, so any other size means a truncated (or foreign) file.

        Raises:
            DatasetError: naming the first shard that is missing, not a file, or of the wrong size.
        """
        for split in self.splits:
            for shard in self.shards(split):
                try:
                    size = shard.path.stat().st_size
                except FileNotFoundError:
                    raise DatasetError(f"{shard.path}: shard missing") from None
                except OSError as exc:
                    raise DatasetError(f"{shard.path}: cannot read shard: {exc}") from None
                if not shard.path.is_file():
                    raise DatasetError(f"{shard.path}: shard is not a file")
                if shard.size is not None and size != shard.size:
                    raise DatasetError(
                        f"{shard.path}: shard is {size} bytes, the dataset JSON says {shard.size} "
                        f"({'truncated' if size < shard.size else 'not the shard that was written'})"
                    )
                if shard.size is None and (size == 0 or size % tarfile.RECORDSIZE):
                    raise DatasetError(
                        f"{shard.path}: shard is {size} bytes, not a whole tar file "
                        f"(a multiple of {tarfile.RECORDSIZE} bytes): truncated"
                    )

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
                actual = sha256_file(shard.path)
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
        try:
            index = check_index(self.name, split, index, self.count(split))
        except DatasetError as exc:
            raise DatasetError(f"{self.path}: {exc}") from None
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
