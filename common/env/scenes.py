"""Where episodes come from: procedurally generated datasets by name, or stored shards by path."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol

from common.data.reader import Dataset
from common.data.registry import DATASETS, generate_scene, generator_for, split_id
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
        self.seed = seed
        self._generator = generator_for(name)
        self.colors = self._generator.colors
        self.shapes = self._generator.shapes

    def count(self, split: str) -> int:
        """Number of scenes in a split (LTRON's sizes)."""
        split_id(split)
        return GENERATED_SPLIT_SIZES[split]

    def scene(self, split: str, index: int) -> Scene:
        """Generate scene `index` of a split."""
        if not 0 <= index < self.count(split):
            raise DatasetError(f"{self.name}: index {index} out of range for split {split!r}")
        return generate_scene(self._generator, self.seed, split, index)


class StoredScenes:
    """A dataset written to shards: streamed with random access, never loaded whole."""

    def __init__(self, path: str | Path) -> None:
        self._dataset = Dataset.open(path)
        self.name = self._dataset.name
        self.colors = self._dataset.colors
        self.shapes = tuple(self._dataset.class_labels)

    def count(self, split: str) -> int:
        """Number of scenes in a split."""
        return self._dataset.count(split)

    def scene(self, split: str, index: int) -> Scene:
        """Read scene `index` of a split."""
        return self._dataset.scene(split, index)


def open_scenes(dataset: str, seed: int = 0) -> SceneSource:
    """A stored dataset when `dataset` is an existing path, else a generated one by name."""
    if Path(dataset).exists():
        return StoredScenes(dataset)
    if dataset in DATASETS:
        return GeneratedScenes(dataset, seed)
    raise DatasetError(
        f"dataset {dataset!r} is neither an existing dataset path nor a known name ({', '.join(DATASETS)})"
    )
