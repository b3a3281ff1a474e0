"""RC-k generator: brick counts, validity (no overlap, connected, removable in reverse), determinism."""

from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import RC_SHAPES
from common.bricks.colors import RC_COLORS
from common.data import rc
from common.data.rc import GenerationError, RCConfig, sample_rc_scene
from common.scene import edits
from common.scene.scene import Scene

SEEDS = {2: 100, 4: 100, 8: 100}


def _removable_snap(scene: Scene, instance: int) -> int | None:
    inst = scene[instance]
    for snap in range(len(inst.shape.snaps)):
        if scene.collision.slide_hit(inst.shape, inst.pose, snap, ignore=instance) is None:
            return snap
    return None


@pytest.mark.parametrize("k", sorted(SEEDS))
def test_rc_scenes_are_valid(k: int) -> None:
    cfg = RCConfig(bricks=k)
    for seed in range(SEEDS[k]):
        scene = sample_rc_scene(cfg, np.random.default_rng(seed))
        assert len(scene) == k
        assert [inst.id for inst in scene] == list(range(1, k + 1))
        for inst in scene:
            assert inst.shape.name in RC_SHAPES
            assert inst.color in RC_COLORS
            assert scene.collision.static_hit(inst.shape, inst.pose, ignore=inst.id) is None, (seed, inst.id)
        assert len(scene.components()) == 1, seed
        np.testing.assert_array_equal(scene[1].pose, np.eye(4))  # first brick upright at the origin
        # Bricks were added with ids 1..k, so removing k..1 undoes the construction; each must slide out.
        for instance in range(k, 0, -1):
            snap = _removable_snap(scene, instance)
            assert snap is not None, f"seed {seed}: brick {instance} cannot slide out along any snap"
            result = edits.remove(scene, instance, snap)
            assert result.ok, result.reason
        assert len(scene) == 0


def test_rc_is_deterministic_by_seed() -> None:
    cfg = RCConfig(bricks=8)
    a = sample_rc_scene(cfg, np.random.default_rng(7)).assembly()
    b = sample_rc_scene(cfg, np.random.default_rng(7)).assembly()
    assert a.equals(b)
    others = [sample_rc_scene(cfg, np.random.default_rng(s)).assembly() for s in range(8, 12)]
    assert not all(a.equals(o) for o in others)


def test_rc_respects_shape_and_colour_subsets() -> None:
    cfg = RCConfig(bricks=5, shapes=("plate_3x3_cut", "wing_2x3_right"), colors=(4,))
    for seed in range(10):
        scene = sample_rc_scene(cfg, np.random.default_rng(seed))
        assert {inst.shape.name for inst in scene} <= {"plate_3x3_cut", "wing_2x3_right"}
        assert {inst.color for inst in scene} == {4}


def test_rc_single_brick() -> None:
    scene = sample_rc_scene(RCConfig(bricks=1), np.random.default_rng(0))
    assert len(scene) == 1 and scene.edges() == []


@pytest.mark.parametrize(
    "kwargs",
    [{"bricks": 0}, {"bricks": -3}, {"bricks": 2, "shapes": ()}, {"bricks": 2, "colors": ()}],
)
def test_bad_config_raises_value_error(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        RCConfig(**kwargs)


def test_unknown_shape_in_config() -> None:
    with pytest.raises(ValueError, match="no_such_brick"):
        RCConfig(bricks=2, shapes=("no_such_brick",))


def test_unknown_colour_in_config() -> None:
    with pytest.raises(ValueError, match="99999"):
        RCConfig(bricks=2, colors=(99999,))


@pytest.mark.parametrize("field", ["bricks", "tries_per_shape", "max_attempts"])
def test_counts_must_be_positive(field: str) -> None:
    with pytest.raises(ValueError, match=field):
        RCConfig(**{"bricks": 2, field: 0})


def test_generation_error_when_nothing_can_attach(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(rc, "_try_attach", lambda *args: None)
    cfg = RCConfig(bricks=3, max_attempts=2)
    with pytest.raises(GenerationError, match="brick 2"):
        sample_rc_scene(cfg, np.random.default_rng(0))
