"""Assembly matching and match statistics: symmetry, tolerance, tie-breaking, exclusions, classification."""

from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_y, transform
from common.data.rc import RCConfig, sample_rc_scene
from common.metrics.matching import match_assemblies, poses_match
from common.metrics.statistics import match_statistics
from common.scene.scene import Scene


def _scene(*bricks: tuple[str, int, np.ndarray]) -> Scene:
    scene = Scene()
    for name, color, pose in bricks:
        scene.add(shape_by_name(name), color, pose)
    return scene


def _at(x: float, y: float, z: float = 0.0, quarter_turns: int = 0) -> np.ndarray:
    return transform(rot_y(quarter_turns), np.array([x, y, z]))


def test_symmetric_shapes_match_in_equivalent_orientations() -> None:
    plate = shape_by_name("plate_2x2").class_id
    wing = shape_by_name("wing_3x6_right").class_id
    assert poses_match(plate, _at(0, 0), _at(0, 0, quarter_turns=1))
    assert poses_match(shape_by_name("brick_2x4").class_id, _at(0, 0), _at(0, 0, quarter_turns=2))
    assert not poses_match(shape_by_name("brick_2x4").class_id, _at(0, 0), _at(0, 0, quarter_turns=1))
    assert not poses_match(wing, _at(0, 0), _at(0, 0, quarter_turns=2))


def test_position_tolerance_is_one_ldu() -> None:
    cid = shape_by_name("brick_2x4").class_id
    assert poses_match(cid, _at(0, 0), _at(0.9, 0))
    assert not poses_match(cid, _at(0, 0), _at(1.5, 0))


@pytest.mark.parametrize("seed", range(4))
def test_recovers_the_rigid_transform_between_copies(seed: int) -> None:
    rng = np.random.default_rng(seed)
    target = sample_rc_scene(RCConfig(bricks=8), rng)
    moved = transform(rot_y(int(rng.integers(1, 4))), np.array([60.0, -16.0, 100.0]))
    copy = Scene()
    for inst in target.instances():
        copy.add(inst.shape, inst.color, moved @ inst.pose)
    m = match_assemblies(copy.assembly(), target.assembly())
    assert len(m) == 8 and m.pairs == {i: i for i in range(1, 9)}
    np.testing.assert_allclose(m.transform @ moved, np.eye(4), atol=1e-9)


def test_colour_and_shape_must_agree() -> None:
    target = _scene(("brick_2x4", 4, _at(0, 0)), ("brick_2x4", 1, _at(0, 24)))
    pred = _scene(("brick_2x4", 4, _at(0, 0)), ("brick_2x4", 14, _at(0, 24)))
    assert match_assemblies(pred.assembly(), target.assembly()).pairs == {1: 1}


def test_a_fixed_transform_and_exclusions() -> None:
    target = _scene(("brick_2x4", 4, _at(0, 0)), ("brick_2x4", 1, _at(0, 24)))
    shifted = _scene(("brick_2x4", 4, _at(200, 0)), ("brick_2x4", 1, _at(200, 24)))
    assert len(match_assemblies(shifted.assembly(), target.assembly(), transform=np.eye(4))) == 0
    assert len(match_assemblies(shifted.assembly(), target.assembly())) == 2
    m = match_assemblies(shifted.assembly(), target.assembly(), exclude_pred={1})
    assert m.pairs == {2: 2}


def test_ties_prefer_the_identity_then_the_oldest_brick() -> None:
    target = _scene(("brick_2x4", 4, _at(0, 0)), ("plate_2x2", 1, _at(-20, 32)))
    # Brick 1 in place, the plate floating elsewhere: both transforms match one brick.
    pred = _scene(("brick_2x4", 4, _at(0, 0)), ("plate_2x2", 1, _at(0, 200)))
    m = match_assemblies(pred.assembly(), target.assembly())
    assert m.pairs == {1: 1} and np.allclose(m.transform, np.eye(4))
    # Neither at the identity: the transform keeping the lowest predicted id wins.
    pred = _scene(("brick_2x4", 4, _at(100, 0)), ("plate_2x2", 1, _at(0, 200)))
    assert match_assemblies(pred.assembly(), target.assembly()).pairs == {1: 1}


def test_statistics_classify_connected_disconnected_extra_and_missing() -> None:
    target = _scene(
        ("brick_2x4", 4, _at(0, 0)), ("brick_2x4", 1, _at(0, 24)), ("plate_2x2", 14, _at(-20, 32))
    )
    # The plate sits on brick 2 one stud over (still mated there) and an extra brick floats.
    pred = _scene(
        ("brick_2x4", 4, _at(0, 0)),
        ("brick_2x4", 1, _at(0, 24)),
        ("plate_2x2", 14, _at(0, 32)),
        ("brick_1x1", 22, _at(0, 300)),
    )
    stats = match_statistics(pred.assembly(), target.assembly())
    assert stats.true_positives == {1: 1, 2: 2}
    assert stats.connected == {} and stats.disconnected == {3: 3}  # its snap ids differ from the target's
    assert stats.false_positives == [4] and stats.false_negatives == []
    assert stats.error == 2 + 1 and not stats.perfect


def test_statistics_connected_when_a_target_connection_is_kept() -> None:
    base = (("brick_2x4", 4, _at(0, 0)), ("brick_2x4", 1, _at(0, 24)))
    target = _scene(*base, ("plate_1x2", 14, _at(-20, 32, 10)))
    # Turned a quarter about its anti-stud 2 (local x = -10): that anti-stud stays on the same stud.
    pred = _scene(*base, ("plate_1x2", 14, _at(-30, 32, 0, quarter_turns=1)))
    stats = match_statistics(pred.assembly(), target.assembly())
    assert stats.connected == {3: 3} and stats.disconnected == {}
    assert stats.error == 1


def test_statistics_missing_brick_costs_three() -> None:
    target = _scene(("brick_2x4", 4, _at(0, 0)), ("brick_2x4", 1, _at(0, 24)))
    pred = _scene(("brick_2x4", 4, _at(0, 0)))
    stats = match_statistics(pred.assembly(), target.assembly())
    assert stats.false_negatives == [2] and stats.error == 3


@pytest.mark.parametrize("name", ["brick_2x4", "plate_2x2", "brick_1x2"])
@pytest.mark.parametrize("x", [-60.0, 20.0, 140.0])
def test_symmetric_ties_prefer_the_transform_closest_to_the_identity(name: str, x: float) -> None:
    # A symmetric brick moved (not turned): shifting it back and also turning it half about its own
    # origin match it equally well; the unturned transform must win, or a rebuilt model comes out
    # judged turned half around.
    target = _scene((name, 4, _at(0, 0)), (name, 4, _at(0, 48)))
    pred = _scene((name, 4, _at(x, 8)), (name, 4, _at(x, 56)))
    m = match_assemblies(pred.assembly(), target.assembly())
    assert len(m) == 2
    np.testing.assert_allclose(m.transform[:3, :3], np.eye(3), atol=1e-9)
