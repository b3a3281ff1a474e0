"""Strict action validation and reset options: malformed input is `bad_action` or a clear error."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Code, Mode, blank_action
from common.errors import EnvOptionError, EnvUsageError
from common.scene.scene import Scene
from tests.fakes import FakeRenderer, tower


def _env(**options: Any) -> BreakAndMakeEnv:
    return BreakAndMakeEnv(renderer=FakeRenderer(), **{"dataset": "rc-2", "snap_maps": True, **options})


def _top_click(obs: dict[str, Any]) -> np.ndarray:
    """A pixel of an anti-stud of the top brick (id 2): a valid disassemble click with button 0."""
    rows, cols = np.nonzero(obs["neg_snaps"][..., 0] == 2)
    return np.array([rows[0], cols[0]], np.int64)


@pytest.mark.parametrize(
    "action, words",
    [
        (blank_action(mode=Mode.PUSH) | {"mode": 5.7}, "mode must be an integer"),
        (blank_action() | {"mode": "5"}, "mode must be an integer"),
        (blank_action() | {"mode": True}, "mode must be an integer"),
        (blank_action() | {"mode": np.bool_(True)}, "mode must be an integer"),
        (blank_action() | {"mode": 9}, "mode must be 0..8"),
        (blank_action() | {"mode": -1}, "mode must be 0..8"),
        ({"mode": int(Mode.INSERT)}, "insert needs shape, color"),
        (blank_action(Mode.PUSH) | {"clik": np.zeros(2, np.int64)}, "unknown action key"),
        ([1, 2, 3], "an action is a dict"),
        (blank_action(Mode.INSERT, shape=1.0, color=0), "shape must be an integer"),
        (blank_action(Mode.INSERT, shape=10_000), "shape must be a class id"),
        (blank_action(Mode.INSERT, shape=1, color=-1), "color must be a palette index"),
        (blank_action(Mode.DISASSEMBLE, click=np.array([500, 3])), "outside the 128x128 image"),
        (blank_action(Mode.DISASSEMBLE, click=np.array([3, -1])), "outside the 128x128 image"),
        (blank_action(Mode.DISASSEMBLE, click=np.array([3.0, 4.0])), "two integers"),
        (blank_action(Mode.DISASSEMBLE, click=np.array([1, 2, 3])), "two integers"),
        (blank_action(Mode.DISASSEMBLE, click="12"), "two integers"),
        (blank_action(Mode.ASSEMBLE, release=np.array([128, 0])), "release (128, 0) is outside"),
        (blank_action(Mode.ROTATE, rotation=0), "rotation must be 1..23"),
        (blank_action(Mode.ROTATE, rotation=24), "rotation must be 1..23"),
        (blank_action(Mode.TRANSLATE, translation=30), "translation must be 0..29"),
        (blank_action(Mode.ASSEMBLE, button=2), "button must be 0 or 1"),
        (blank_action(Mode.ASSEMBLE, button=False), "button must be an integer"),
    ],
)
def test_malformed_actions_are_bad_action_and_change_nothing(action: Any, words: str) -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    before, stack = env.scene.assembly(), len(env.stack)
    _, reward, terminated, truncated, info = env.step(action)
    assert info["code"] == Code.BAD_ACTION and not info["ok"]
    assert words in info["reason"]
    assert reward == 0.0 and not terminated
    assert env.scene.assembly().equals(before) and len(env.stack) == stack
    env.close()


def test_well_formed_numpy_fields_are_accepted() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    action = blank_action(Mode.DISASSEMBLE, button=np.int64(0), click=_top_click(obs))
    action["mode"] = np.array(int(Mode.DISASSEMBLE))  # a 0-d array, as some samplers give
    _, _, _, _, info = env.step(action)
    assert info["ok"] and info["code"] == Code.OK and len(env.scene) == 1
    env.close()


def test_a_click_on_the_background_inside_the_image_is_no_snap() -> None:
    env = _env()
    env.reset(options={"scene": tower()})
    _, _, _, _, info = env.step(blank_action(Mode.DISASSEMBLE, click=np.array([0, 0])))
    assert info["code"] == Code.NO_SNAP
    env.close()


def test_every_info_code_is_a_named_code() -> None:
    env = _env(max_steps=300)
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert isinstance(info["code"], Code)
        if terminated or truncated:
            env.reset()
    env.close()


@pytest.mark.parametrize(
    "options, error, words",
    [
        ({"indx": 1}, EnvOptionError, "unknown reset option"),
        ({"index": 1.5}, EnvOptionError, "must be an integer"),
        ({"index": "3"}, EnvOptionError, "must be an integer"),
        ({"index": True}, EnvOptionError, "must be an integer"),
        ({"scene": "tower.ldr"}, EnvOptionError, "must be a Scene"),
        ({"scene": Scene(), "index": 0}, EnvOptionError, "not both"),
        ([("index", 1)], EnvOptionError, "must be a dict"),
    ],
)
def test_bad_reset_options_raise_a_clear_error(options: Any, error: type[Exception], words: str) -> None:
    env = _env()
    with pytest.raises(error, match=words):
        env.reset(options=options)
    env.close()


def test_step_before_reset_and_after_the_end_raise() -> None:
    env = _env()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(blank_action(Mode.PUSH))
    env.reset(seed=0)
    _, _, terminated, _, _ = env.step(blank_action(Mode.DONE))
    assert terminated
    with pytest.raises(EnvUsageError, match="call reset"):
        env.step(blank_action(Mode.INSERT, shape=1, color=0))
    assert len(env.scene) > 0  # the refused insert did nothing
    env.reset(seed=0)  # and reset makes the env usable again
    _, _, terminated, _, info = env.step(blank_action(Mode.PUSH))
    assert info["ok"] and not terminated
    env.close()


def test_step_after_truncation_raises() -> None:
    env = _env(max_steps=2, max_steps_without_instruction=None)
    env.reset(seed=0)
    env.step(blank_action(Mode.POP))
    _, _, _, truncated, info = env.step(blank_action(Mode.POP))
    assert truncated and "scores" in info
    with pytest.raises(EnvUsageError):
        env.step(blank_action(Mode.POP))
    env.close()


def test_a_given_renderer_of_another_size_is_refused() -> None:
    with pytest.raises(ValueError, match="64x64"):
        BreakAndMakeEnv(renderer=FakeRenderer(64, 64))
