"""Dataset registry: scenes start at the identity and stay in the world; seeds and indices are checked."""

from __future__ import annotations

import numpy as np
import pytest

from common.data.registry import (
    DATASETS,
    check_index,
    check_seed,
    generate_scene,
    generator_for,
    scene_rng,
    split_id,
)
from common.errors import DatasetError
from common.scene.scene import WORLD_LIMIT

SCENES = {"rc-2": 300, "rc-4": 300, "rc-8": 300, "rc-v": 200}
"""Scenes checked per dataset (train and test each): about 10 s in all on one core."""


@pytest.mark.parametrize("name", sorted(DATASETS))
def test_instance_1_is_at_the_identity_and_inside_the_world(name: str) -> None:
    assert set(SCENES) == set(DATASETS)  # a new generator gets checked too
    gen = generator_for(name)
    for split in ("train", "test"):
        for index in range(SCENES[name]):
            scene = generate_scene(gen, 0, split, index)
            # Exactly the identity: the expert's rebuild starts there, so any offset is an error.
            assert np.array_equal(scene[1].pose, np.eye(4)), (name, split, index)
            for inst in scene.instances():
                assert np.isin(inst.pose[:3, :3], (-1.0, 0.0, 1.0)).all(), (name, index, inst.id)
                assert np.abs(inst.bounds).max() <= WORLD_LIMIT
            assert len(scene.components()) == 1


def test_seeds_splits_and_indices_are_checked() -> None:
    for seed in (-1, 1.5, True, "3"):
        with pytest.raises(DatasetError, match="seed must be an integer >= 0"):
            check_seed(seed)  # type: ignore[arg-type]
    with pytest.raises(DatasetError, match="seed must be an integer >= 0, got -1"):
        scene_rng(-1, "train", 0)
    assert check_seed(np.int64(7)) == 7
    with pytest.raises(DatasetError, match="unknown split 'dev'"):
        split_id("dev")
    assert check_index("rc-4", "test", np.int64(999), 1000) == 999
    with pytest.raises(
        DatasetError, match=r"index 1000 out of range: split 'test' of rc-4 has 1000 scenes \(0\.\.999\)"
    ):
        check_index("rc-4", "test", 1000, 1000)
    with pytest.raises(DatasetError, match=r"index 0 out of range: split 'val' of x has 0 scenes$"):
        check_index("x", "val", 0, 0)
    with pytest.raises(DatasetError, match="scene index must be an integer, got 1.5"):
        check_index("rc-4", "test", 1.5, 10)  # type: ignore[arg-type]
