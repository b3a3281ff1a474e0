"""Paper mode reproduces LTRON's metric behaviours; each case's numbers follow LTRON's evaluation.py."""

from __future__ import annotations

import numpy as np
import pytest

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_x, rot_y, rot_z, transform
from common.metrics.matching import match_assemblies
from common.metrics.scores import score
from common.scene.assembly import Assembly
from common.scene.scene import Scene

RED, BLUE = 4, 1


def _assembly(*bricks: tuple[str, int, np.ndarray]) -> Assembly:
    scene = Scene()
    for name, color, pose in bricks:
        scene.add(shape_by_name(name), color, pose, check_collision=False)
    return scene.assembly()


def _at(x: float, rotation: np.ndarray | None = None) -> np.ndarray:
    return transform(rotation, np.array([x, 0.0, 0.0]))


def _pair(second: str = "brick_2x4", x: float = 80.0, rotation: np.ndarray | None = None) -> Assembly:
    """A red 2x4 brick at the origin and a blue brick beside it (not connected: no edges)."""
    return _assembly(("brick_2x4", RED, _at(0.0)), (second, BLUE, _at(x, rotation)))


def _scores(pred: Assembly, target: Assembly, mode: str) -> tuple[float, float, float, float]:
    s = score(pred, target, mode=mode)  # type: ignore[arg-type]
    return (s.f1b, s.f1e, s.f1a, s.aed)


def test_f1_of_nothing_against_nothing_is_zero_in_paper_mode() -> None:
    # LTRON's precision and recall are 0 when their denominators are; a one-brick target has no edges.
    one = _assembly(("brick_2x4", RED, _at(0.0)))
    assert _scores(one, one, "paper") == (1.0, 0.0, 1.0, 0.0)
    assert _scores(one, one, "fixed") == (1.0, 1.0, 1.0, 0.0)
    empty = Assembly.empty()
    assert _scores(empty, empty, "paper") == (0.0, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("shape", "flip"),
    [("brick_2x4", rot_x(2)), ("brick_2x4", rot_z(2)), ("plate_2x2", rot_x(2)), ("plate_2x2", rot_z(2))],
)
def test_any_half_turn_matches_a_part_with_y_symmetry_in_paper_mode(shape: str, flip: np.ndarray) -> None:
    # A half turn has no antisymmetric part, so LTRON's axis defaults to +Y, where ry180/ry90 live.
    target = _pair(shape)
    pred = _pair(shape, rotation=flip)
    assert _scores(pred, target, "paper") == (1.0, 0.0, 1.0, 0.0)
    assert _scores(pred, target, "fixed") == (1.0, 1.0, 0.5, 1.0)  # upside down is another pose


def test_candidates_come_from_raw_poses_in_paper_mode() -> None:
    # Each brick turned a half about its own origin: the identity matches both modulo symmetry, but
    # LTRON only proposes pose_b @ inverse(pose_a), a half turn about one brick's origin.
    target = _assembly(("brick_2x4", RED, _at(0.0)), ("brick_2x4", BLUE, _at(80.0)))
    pred = _assembly(("brick_2x4", RED, _at(0.0, rot_y(2))), ("brick_2x4", BLUE, _at(80.0, rot_y(2))))
    assert _scores(pred, target, "paper") == (1.0, 0.0, 0.5, 1.0)
    assert _scores(pred, target, "fixed") == (1.0, 1.0, 1.0, 0.0)


@pytest.mark.parametrize(("offset", "f1a"), [(0.005, 1.0), (0.5, 0.5), (0.99, 0.5), (1.5, 0.5)])
def test_position_gate_is_a_hundredth_of_an_ldu_in_paper_mode(offset: float, f1a: float) -> None:
    target = _pair()
    pred = _pair(x=80.0 + offset)
    assert score(pred, target, mode="paper").f1a == f1a
    assert score(pred, target).f1a == (1.0 if offset <= 1.0 else 0.5)


def test_paper_ties_go_to_the_transform_ltron_meets_first() -> None:
    # Two equally good alignments of one red brick; LTRON's loop pairs predicted 1 with target 1 first.
    target = _assembly(("brick_1x1", RED, _at(0.0)), ("brick_1x1", RED, _at(100.0)))
    pred = _assembly(("brick_1x1", RED, _at(40.0)))
    m = match_assemblies(pred, target, mode="paper")
    assert m.pairs == {1: 1}
