"""The step that ends an episode scores its prediction; before the make phase the prediction is empty."""

from __future__ import annotations

import numpy as np

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Mode, Phase, blank_action
from common.scene.assembly import Assembly
from tests.fakes import FakeRenderer

EMPTY = {"f1b": 0.0, "f1e": 0.0, "f1a": 0.0}


def _env(**options: object) -> BreakAndMakeEnv:
    return BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-4", split="test", **options)


def test_done_in_the_break_phase_scores_an_empty_rebuild() -> None:
    env = _env()
    env.reset(seed=0, options={"index": 0})
    target = len(env.target_assembly)
    _, _, terminated, _, info = env.step(blank_action(Mode.DONE))
    assert terminated
    assert {k: info["scores"][k] for k in EMPTY} == EMPTY
    assert info["scores"]["aed"] > 0 and info["scores"]["aed"] == env.scores().aed
    assert env.prediction().equals(Assembly.empty()) and target > 0
    env.close()


def test_truncation_in_the_break_phase_also_scores_empty() -> None:
    env = _env(max_steps=3, max_steps_without_instruction=None)
    env.reset(seed=0, options={"index": 1})
    infos = [env.step(blank_action(Mode.POP))[4] for _ in range(3)]
    assert "scores" not in infos[0] and "scores" not in infos[1]
    assert infos[2]["scores"]["f1a"] == 0.0
    env.close()


def test_done_in_the_make_phase_scores_the_scene() -> None:
    env = _env()
    env.reset(seed=0, options={"index": 2})
    env.step(blank_action(Mode.PHASE))
    assert env.phase == Phase.MAKE and env.prediction().equals(env.scene.assembly())
    _, _, terminated, _, info = env.step(blank_action(Mode.DONE))
    assert terminated and info["scores"] == env.scores().as_dict()
    env.close()


def test_state_is_a_snapshot_of_the_public_facts() -> None:
    env = _env(selective_modification=True)
    obs, _ = env.reset(seed=3, options={"index": 3})
    state = env.state()
    assert state.scene is env.scene and state.phase == Phase.BREAK and state.steps == 0
    assert state.scene_index == 3 and not state.ended
    assert len(state.stack) == 1 and state.stack[0].equals(env.initial_assembly)
    assert state.recolor is not None and state.recolor_codes == tuple(env.colors[i] for i in state.recolor)
    np.testing.assert_array_equal(state.pos_snaps, env.renderer.render(env.scene, env.camera).pos_snaps)
    assert not state.pos_snaps.flags.writeable
    env.step(blank_action(Mode.DONE))
    assert env.state().ended and env.state().steps == 1
    env.close()
