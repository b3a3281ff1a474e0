"""Where episodes come from: procedurally generated datasets by name, or stored shards by path."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

from common.data.reader import Dataset
from common.data.registry import DATASETS, check_index, check_seed, generate_scene, generator_for, split_id
from common.errors import DatasetError
from common.scene.scene import Scene

GENERATED_SPLIT_SIZES = {"train": 50_000, "test": 1_000, "val": 1_000}
"""Split sizes of a named dataset generated on the fly (LTRON's RC sizes)."""


class SceneSource(Protocol):
    """Random access to the target scenes of a dataset."""

    name: str
    colors: tuple[int, ...]
    shapes: tuple[str, ...]

    def count(self, split: str) -> int:
        """Number of scenes in a split."""
        ...

    def scene(self, split: str, index: int) -> Scene:
        """Scene `index` of a split."""
        ...


class GeneratedScenes:
    """A named dataset generated on demand: scene i equals scene i of `instructionet data make`.

    Generating an RC-8 scene takes about as long as rendering a few frames, so reset needs no files.
    """

    def __init__(self, name: str, seed: int = 0) -> None:
        self.name = name
        self.seed = check_seed(seed)
        self.generator = generator_for(name)
        self.colors = self.generator.colors
        self.shapes = self.generator.shapes

    def count(self, split: str) -> int:
        """Number of scenes in a split (LTRON's sizes)."""
        split_id(split)
        return GENERATED_SPLIT_SIZES[split]

    def scene(self, split: str, index: int) -> Scene:
        """Generate scene `index` of a split."""
        index = check_index(self.name, split, index, self.count(split))
        return generate_scene(self.generator, self.seed, split, index)


class StoredScenes:
    """A dataset written to shards: streamed with random access, never loaded whole."""

    def __init__(self, path: str | Path) -> None:
        self.dataset = Dataset.open(path)
        self.name = self.dataset.name
        self.colors = self.dataset.colors
        self.shapes = tuple(self.dataset.class_labels)

    def count(self, split: str) -> int:
        """Number of scenes in a split."""
        return self.dataset.count(split)

    def scene(self, split: str, index: int) -> Scene:
        """Read scene `index` of a split."""
        return self.dataset.scene(split, index)


_WHAT = f"a dataset name ({', '.join(DATASETS)}) or the path of a stored dataset (its JSON or its directory)"


def open_scenes(dataset: str | None = None, seed: int = 0, path: str | Path | None = None) -> SceneSource:
    """The scenes of a generated dataset by name, or of a stored one by path; give one of the two.

    Args:
        dataset: a name of DATASETS, generated on demand with `seed`. For compatibility an existing
            path is accepted here too; a name always wins, so a folder called ``rc-4`` (the shard
            folder `data make` writes) cannot hide the generated rc-4.
        seed: the generated dataset's seed (a stored dataset has its own).
        path: a stored dataset: its JSON, or the directory holding exactly one.

    Raises:
        DatasetError: both or neither given, an unknown name that is no existing path, or any error
            opening the stored dataset.
    """
    if path is not None:
        if dataset is not None:
            raise DatasetError(f"give {_WHAT}, not both (got {dataset!r} and {str(path)!r})")
        return StoredScenes(path)
    if dataset is None:
        raise DatasetError(f"give {_WHAT}")
    if dataset in DATASETS:
        return GeneratedScenes(dataset, seed)
    if Path(dataset).exists():
        return StoredScenes(dataset)
    raise DatasetError(f"dataset {dataset!r} is neither a known name nor an existing path; give {_WHAT}")
