"""match_statistics: its memo answers equal content with the result it computed, and stays bounded."""

from __future__ import annotations

import numpy as np

from common.bricks.catalog import shape_by_name
from common.bricks.rotations import transform
from common.metrics import statistics
from common.metrics.statistics import MEMO_SIZE, match_statistics
from common.scene.assembly import Assembly
from common.scene.scene import Scene


def _tower(dx: float = 0.0) -> Assembly:
    """A red 2x4 brick with a blue one on it, the blue one moved `dx` LDU along x."""
    scene = Scene()
    scene.add(shape_by_name("brick_2x4"), 4, np.eye(4))
    scene.add(shape_by_name("brick_2x4"), 1, transform(translation=np.array([dx, 24.0, 0.0])))
    return scene.assembly()


def test_equal_content_is_answered_from_the_memo_and_a_change_is_not() -> None:
    target = _tower()
    first = match_statistics(_tower(20.0), target)
    again = match_statistics(_tower(20.0), _tower())  # new arrays, the same content
    assert again is first
    fresh = statistics._statistics(_tower(20.0), target, None)
    assert (first.connected, first.disconnected) == (fresh.connected, fresh.disconnected)
    assert first.error == fresh.error
    assert match_statistics(target, target).perfect and not first.perfect
    assert match_statistics(_tower(40.0), target) is not first


def test_a_given_transform_is_not_remembered_and_the_memo_is_bounded() -> None:
    target = _tower()
    at = match_statistics(_tower(20.0), target, np.eye(4))
    assert at is not match_statistics(_tower(20.0), target, np.eye(4))
    for i in range(MEMO_SIZE + 10):
        match_statistics(_tower(20.0 * (i + 3)), target)
    assert len(statistics._MEMO) == MEMO_SIZE
