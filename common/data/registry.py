"""Dataset names -> scene generators, and the per-scene seeding that makes every scene reproducible."""

from __future__ import annotations

import dataclasses
import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from common.data.rc import RCConfig, sample_rc_scene
from common.data.vehicles import VEHICLE_COLORS, VEHICLE_SHAPES, VehicleConfig, sample_vehicle
from common.errors import DatasetError
from common.scene.scene import Scene

SPLIT_IDS: dict[str, int] = {"train": 0, "test": 1, "val": 2}
"""Split name -> the id mixed into every scene's seed, so each split has its own random stream."""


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


def check_seed(seed: int) -> int:
    """The seed itself; DatasetError unless it is an integer >= 0 (numpy's seeds are non-negative)."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise DatasetError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def scene_rng(seed: int, split: str, index: int) -> np.random.Generator:
    """The random generator of scene `index` of `split`: independent of shard size and worker count."""
    return np.random.default_rng([check_seed(seed), split_id(split), index])


def generate_scene(generator: SceneGenerator, seed: int, split: str, index: int) -> Scene:
    """Scene `index` of `split` exactly as `write_dataset` generates it."""
    return generator.sample(generator.config, scene_rng(seed, split, index))


def check_index(name: str, split: str, index: int, count: int) -> int:
    """The index as an int; DatasetError naming the valid range unless 0 <= index < count."""
    try:
        index = operator.index(index)
    except TypeError:
        raise DatasetError(f"scene index must be an integer, got {index!r}") from None
    if not 0 <= index < count:
        valid = f" (0..{count - 1})" if count else ""
        raise DatasetError(f"index {index} out of range: split {split!r} of {name} has {count} scenes{valid}")
    return index
