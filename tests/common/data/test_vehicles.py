from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cli import main
from common.bricks.catalog import shape_by_name
from common.bricks.shape import Polarity
from common.bricks.vehicle_parts import STUD, WHEEL_PIN
from common.data.reader import Dataset
from common.data.registry import DATASETS, generate_scene, generator_for
from common.data.tiler import FILL_PARTS, greedy_layout, layer_steps, part_for
from common.data.vehicles import (
    VEHICLE_COLORS,
    VEHICLE_SHAPES,
    VehicleConfig,
    sample_vehicle,
    sample_vehicle_with_logprob,
    vehicle_entropy,
)
from common.scene.edits import remove
from common.scene.scene import Scene

SEEDS = range(60)


@pytest.fixture(scope="module")
def vehicles() -> list[tuple[Scene, float, float]]:
    cfg = VehicleConfig()
    return [sample_vehicle_with_logprob(cfg, np.random.default_rng(seed)) for seed in SEEDS]


def _scenes(vehicles: list[tuple[Scene, float, float]]) -> list[Scene]:
    return [scene for scene, _, _ in vehicles]


# ------------------------------------------------------------------------- tiler


def test_layout_covers_every_free_cell_once_with_largest_parts() -> None:
    free = np.ones((4, 12), dtype=bool)
    assert [(p.w, p.l) for p in greedy_layout(free, 1)] == [(4, 12)]
    assert [(p.w, p.l) for p in greedy_layout(np.ones((2, 12), bool), 3)] == [(2, 10), (2, 2)]
    rng = np.random.default_rng(0)
    for height in (1, 3):
        for _ in range(50):
            free = rng.random((int(rng.integers(1, 6)), int(rng.integers(1, 14)))) < 0.8
            covered = np.zeros(free.shape, dtype=int)
            for p in greedy_layout(free, height):
                covered[p.i : p.i + p.w, p.j : p.j + p.l] += 1
                shape, rotation = part_for(p.w, p.l, height)
                assert shape.name in FILL_PARTS[height]
                ext = np.abs(rotation) @ (shape.bbox[1] - shape.bbox[0])
                assert round(ext[0] / 20) == p.w and round(ext[2] / 20) == p.l
            assert np.array_equal(covered, free.astype(int))


def test_layer_steps_bricks_first() -> None:
    assert list(layer_steps(9)) == [3, 3, 3]
    assert list(layer_steps(7)) == [3, 3, 1]
    assert list(layer_steps(1)) == [1]


# ------------------------------------------------------------------------- generator properties


def test_brick_counts(vehicles: list[tuple[Scene, float, float]]) -> None:
    counts = [len(s) for s in _scenes(vehicles)]
    assert min(counts) >= 19 and max(counts) <= 73
    assert 25 <= float(np.mean(counts)) <= 37
    assert max(counts) - min(counts) >= 15  # varied sizes


def test_size_distribution_is_near_the_papers() -> None:
    # The paper: 19..73 bricks, mean about 31. 300 dataset scenes give the mean to about +-0.45
    # (docs/vehicles.md has 1000); the grammar's parameters, not the redraw bounds, set it.
    gen = generator_for("rc-v")
    counts = np.array([len(generate_scene(gen, 0, "train", i)) for i in range(300)])
    assert counts.min() >= 19 and counts.max() <= 73
    assert 30.0 <= counts.mean() <= 32.5
    assert np.percentile(counts, 5) <= 23 and counts.max() >= 50  # small and large vehicles both


def test_ids_follow_insertion_order(vehicles: list[tuple[Scene, float, float]]) -> None:
    for scene in _scenes(vehicles):
        assert [inst.id for inst in scene.instances()] == list(range(1, len(scene) + 1))


def test_no_interpenetration_and_one_component(vehicles: list[tuple[Scene, float, float]]) -> None:
    for scene in _scenes(vehicles):
        for inst in scene.instances():
            assert scene.collision.static_hit(inst.shape, inst.pose, ignore=inst.id) is None, inst.shape.name
        assert len(scene.components()) == 1


def test_chassis_at_the_identity_facing_x(vehicles: list[tuple[Scene, float, float]]) -> None:
    fill = {*FILL_PARTS[1], *FILL_PARTS[3]}
    for scene in _scenes(vehicles):
        chassis = scene[1]
        assert chassis.shape.name.startswith("plate_2x") and np.array_equal(chassis.pose, np.eye(4))
        # Axles run across the vehicle, under the chassis: the front faces +X, the wheel pins +-Z.
        axles = [i for i in scene.instances() if i.shape.name == "axle_plate_2x2"]
        assert len(axles) == 2
        for axle in axles:
            assert axle.pose[1, 3] < 0.0
            pins = [s for s in axle.shape.snaps if s.kind == WHEEL_PIN]
            assert all(abs((axle.pose[:3, :3] @ s.axis)[2]) == 1.0 for s in pins)
        # The re-posing kept the body on the lattice: upright fill parts on 10-LDU cells and plate layers.
        for inst in scene.instances():
            if inst.shape.name in fill and inst.pose[1, 1] == 1.0:
                x, y, z = inst.pose[:3, 3]
                assert x % 10 == 0 and z % 10 == 0 and y % 8 == 0, (inst.shape.name, x, y, z)


def test_reverse_insertion_order_disassembly_obeys_the_motion_rule(
    vehicles: list[tuple[Scene, float, float]],
) -> None:
    for scene in _scenes(vehicles)[:30]:
        work = scene.copy()
        for inst in reversed(work.instances()):
            results = (remove(work, inst.id, snap) for snap in range(len(inst.shape.snaps)))
            assert any(results), f"brick {inst.id} ({inst.shape.name}) is captive"
        assert len(work) == 0


def test_side_facing_connections(vehicles: list[tuple[Scene, float, float]]) -> None:
    with_light = 0
    for scene in _scenes(vehicles):
        sideways = set()
        for a, _, snap_a, _ in scene.edges():
            inst = scene[a]
            snap = inst.shape.snaps[snap_a]
            if snap.polarity == Polarity.STUD and abs((inst.pose[:3, :3] @ snap.axis)[1]) < 1e-6:
                sideways.add((snap.kind, inst.shape.name))
        assert (WHEEL_PIN, "axle_plate_2x2") in sideways  # every vehicle: 4 wheels on side pins
        with_light += (STUD, "brick_1x1_headlight") in sideways
    assert with_light >= 0.15 * len(SEEDS)


def test_vocabulary_is_declared(vehicles: list[tuple[Scene, float, float]]) -> None:
    for scene in _scenes(vehicles):
        for inst in scene.instances():
            assert inst.shape.name in VEHICLE_SHAPES
            assert inst.color in VEHICLE_COLORS
    for name in VEHICLE_SHAPES:
        shape_by_name(name)


def test_deterministic_for_a_seed() -> None:
    a = sample_vehicle(VehicleConfig(), np.random.default_rng(123))
    b = sample_vehicle(VehicleConfig(), np.random.default_rng(123))
    assert [(i.shape.name, i.color) for i in a.instances()] == [
        (i.shape.name, i.color) for i in b.instances()
    ]
    assert all(np.array_equal(x.pose, y.pose) for x, y in zip(a.instances(), b.instances(), strict=True))
    c = sample_vehicle(VehicleConfig(), np.random.default_rng(124))
    assert [i.shape.name for i in a.instances()] != [i.shape.name for i in c.instances()]


def test_log_probabilities_finite_and_negative(vehicles: list[tuple[Scene, float, float]]) -> None:
    for _, shape_logp, color_logp in vehicles:
        assert math.isfinite(shape_logp) and math.isfinite(color_logp)
        assert shape_logp < 0 and color_logp < 0


def test_entropy_estimate() -> None:
    stats = vehicle_entropy(samples=40, seed=1)
    assert stats["samples"] == 40
    # Measured over 2000 samples (docs/vehicles.md): about 24 and 30 bits; 40 samples give +-1 bit.
    assert stats["shape_bits"] > 20.0 and stats["color_bits"] > 26.0
    assert 19 <= stats["bricks_min"] <= stats["bricks_mean"] <= stats["bricks_max"] <= 73
    assert stats["ms_per_vehicle"] > 0


def test_config_validation() -> None:
    with pytest.raises(ValueError):
        VehicleConfig(min_bricks=40, max_bricks=30)
    with pytest.raises(ValueError):
        VehicleConfig(max_attempts=0)
    with pytest.raises(ValueError):
        VehicleConfig(bumper=1.5)


def test_without_rotor() -> None:
    cfg = VehicleConfig(rotor=False)
    for seed in range(20):
        scene = sample_vehicle(cfg, np.random.default_rng(seed))
        assert "propeller_4_blade" not in {i.shape.name for i in scene.instances()}


# ------------------------------------------------------------------------- dataset and CLI


def test_registered_dataset_matches_the_sampler() -> None:
    assert "rc-v" in DATASETS
    gen = generator_for("rc-v")
    assert gen.shapes == VEHICLE_SHAPES and gen.describe()["type"] == "VehicleConfig"
    scene = generate_scene(gen, 0, "train", 3)
    assert 19 <= len(scene) <= 73


def test_data_make_rc_v(tmp_path: Path) -> None:
    assert (
        main(["data", "make", "rc-v", "--train", "4", "--test", "2", "--out", str(tmp_path), "--no-progress"])
        == 0
    )
    doc = json.loads((tmp_path / "rc-v.json").read_text())
    assert {s: doc["splits"][s]["count"] for s in doc["splits"]} == {"train": 4, "test": 2}
    assert doc["class_labels"]["wheel_small"] == shape_by_name("wheel_small").class_id
    ds = Dataset.open(tmp_path / "rc-v.json")
    gen = generator_for("rc-v")
    for split, n in (("train", 4), ("test", 2)):
        for i in range(n):
            read, made = ds.scene(split, i), generate_scene(gen, 0, split, i)
            assert [x.shape.name for x in read.instances()] == [x.shape.name for x in made.instances()]
            assert read.edges() == made.edges()


@pytest.mark.egl
def test_data_show_writes_a_grid(tmp_path: Path) -> None:
    from PIL import Image

    out = tmp_path / "grid.png"
    assert main(["data", "show", "rc-v", "--count", "5", "--size", "64", "--out", str(out)]) == 0
    with Image.open(out) as image:
        assert image.size == (3 * 64, 2 * 64)
        pixels = np.asarray(image.convert("RGB"))
    assert pixels.reshape(-1, 3).std(axis=0).max() > 5  # something was drawn
