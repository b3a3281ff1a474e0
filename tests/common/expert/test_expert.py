"""The online expert: solves RC scenes, labels any state, equally correct cursor masks, early termination."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from common.bricks.catalog import shape_by_id
from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import Mode, Phase
from common.expert.expert import Expert
from common.expert.state import ExpertLabel, ExpertState
from common.metrics.scores import score
from common.rollout.episode import rollout, run_episode
from common.rollout.policy import ExpertPolicy, Mixture, RandomPolicy
from common.scene import edits
from tests.fakes import FakeRenderer

pytestmark = pytest.mark.egl


def _label(env: BreakAndMakeEnv, seed: int = 0) -> ExpertLabel:
    return Expert().label(ExpertState.from_env(env), np.random.default_rng(seed))


def _snap_at(env: BreakAndMakeEnv, pixel: np.ndarray, stud: bool) -> tuple[int, int]:
    frame = env._current_frame()
    snap_map = frame.pos_snaps if stud else frame.neg_snaps
    instance, snap = snap_map[int(pixel[0]), int(pixel[1])].tolist()
    return instance, snap


@pytest.mark.parametrize("dataset, scenes", [("rc-2", 6), ("rc-4", 4), ("rc-8", 3)])
def test_expert_alone_rebuilds_rc_scenes_exactly(dataset: str, scenes: int) -> None:
    env = BreakAndMakeEnv(dataset=dataset, split="test")
    for index in range(scenes):
        episode = rollout(env, ExpertPolicy(), seed=index, index=index)
        assert episode.solved, (index, episode)
        assert episode.scores.as_dict() == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0}
        assert episode.steps >= 4 * len(env.initial_assembly) - 2
    env.close()


def test_first_label_is_a_removal_whose_whole_mask_is_correct() -> None:
    env = BreakAndMakeEnv(dataset="rc-4", split="test")
    env.reset(seed=0, options={"index": 3})
    label = _label(env)
    assert label.valid and label.kind == "disassemble"
    assert label.action["mode"] == Mode.DISASSEMBLE
    row, col = label.action["click"]
    assert label.click_mask[row, col]
    assert not label.release_mask.any()
    stud = label.action["button"] == 1
    for pixel in np.argwhere(label.click_mask):
        instance, snap = _snap_at(env, pixel, stud)
        assert instance > 0
        assert edits.remove(env.scene, instance, snap, commit=False).ok
    env.close()


def test_break_phase_pushes_after_each_removal_and_switches_phase_when_empty() -> None:
    env = BreakAndMakeEnv(dataset="rc-2", split="test")
    env.reset(seed=0, options={"index": 0})
    kinds = []
    while env.phase == Phase.BREAK:
        label = _label(env)
        kinds.append(label.kind)
        env.step(label.action)
    # Two bricks: remove, push, remove, then switch phase (no push of the empty scene).
    assert kinds == ["disassemble", "push", "disassemble", "phase"]
    assert len(env.stack) == 2
    env.close()


def test_make_phase_inserts_the_missing_brick_then_assembles_it() -> None:
    env = BreakAndMakeEnv(dataset="rc-2", split="test")
    env.reset(seed=0, options={"index": 5})
    while env.phase == Phase.BREAK:
        env.step(_label(env).action)
    label = _label(env)
    assert label.kind == "insert"
    top = env.stack.top
    assert top is not None
    (only,) = top.assembly.instance_ids
    assert shape_by_id(label.action["shape"]).class_id == top.assembly.shape[only]
    assert env.colors[label.action["color"]] == top.assembly.color[only]
    kinds = []
    for _ in range(12):
        label = _label(env)
        kinds.append(label.kind)
        if label.kind == "assemble":
            row, col = label.action["release"]
            assert label.release_mask[row, col] and label.click_mask[tuple(label.action["click"])]
        _, _, terminated, _, info = env.step(label.action)
        assert info["ok"], info["reason"]
        if terminated:
            break
    assert kinds[:2] == ["insert", "pop"] and kinds[-1] == "done" and "assemble" in kinds
    env.close()


def test_gives_up_when_two_bricks_vanish_without_a_push() -> None:
    env = BreakAndMakeEnv(dataset="rc-4", split="test")
    env.reset(seed=0, options={"index": 1})
    env.step(_label(env).action)  # remove one brick, but do not push
    label = _label(env)
    assert label.kind == "push"
    env.step(_removal(env))
    label = _label(env)
    assert not label.valid and label.kind == "terminate"
    assert "2 bricks" in label.reason
    env.close()


def _removal(env: BreakAndMakeEnv) -> dict[str, Any]:
    """A valid disassemble action chosen without the expert's push discipline."""
    probe = Expert().label(
        ExpertState(
            scene=env.scene,
            stack=[env.scene.assembly()],  # pretend the current state was just pushed
            target=env.target_assembly,
            phase=Phase.BREAK,
            pos_snaps=env._current_frame().pos_snaps,
            neg_snaps=env._current_frame().neg_snaps,
            axis_frame=env.camera.axis_frame(),
            colors=env.colors,
        ),
        np.random.default_rng(0),
    )
    assert probe.kind == "disassemble"
    return probe.action


def test_recovers_from_a_wrong_insert_by_removing_it() -> None:
    env = BreakAndMakeEnv(dataset="rc-2", split="test")
    env.reset(seed=0, options={"index": 2})
    while env.phase == Phase.BREAK:
        env.step(_label(env).action)
    insert = _label(env)
    wrong = dict(insert.action, color=(insert.action["color"] + 1) % len(env.colors))
    env.step(wrong)
    label = _label(env)
    assert label.kind == "disassemble"
    (wrong_id,) = [i.id for i in env.scene.instances()]
    row, col = label.action["click"]
    assert _snap_at(env, np.array([row, col]), label.action["button"] == 1)[0] == wrong_id
    episode_steps = 0
    while True:
        label = _label(env)
        assert label.valid, label.reason
        _, _, terminated, truncated, _ = env.step(label.action)
        episode_steps += 1
        if terminated or truncated:
            break
    assert terminated and score(env.scene.assembly(), env.target_assembly).f1a == 1.0
    env.close()


def test_selective_modification_inserts_the_new_colour() -> None:
    env = BreakAndMakeEnv(dataset="rc-4", split="test", selective_modification=True)
    for index in range(6):
        episode = rollout(env, ExpertPolicy(), seed=index, index=index)
        assert episode.solved, index
        assert score(env.scene.assembly(), env.initial_assembly).f1b < 1.0  # the recolour happened
    env.close()


def test_labels_are_deterministic_for_a_seed() -> None:
    env = BreakAndMakeEnv(dataset="rc-8", split="test")
    env.reset(seed=0, options={"index": 4})
    a, b = _label(env, seed=9), _label(env, seed=9)
    assert a.kind == b.kind and np.array_equal(a.action["click"], b.action["click"])
    np.testing.assert_array_equal(a.click_mask, b.click_mask)
    env.close()


def test_with_random_steps_the_expert_recovers_or_gives_up_cleanly() -> None:
    """A quarter of random steps: some episodes are still rebuilt exactly, some after a random edit."""
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-4", split="test")  # the real snap maps
    mixture = Mixture(0.75, RandomPolicy(env.action_space))
    solved = recovered = gave_up = 0
    for index in range(40):
        steps = list(run_episode(env, mixture, seed=index, index=index))
        last = steps[-1]
        assert last.last and not any(s.last for s in steps[:-1])
        assert last.scores is not None and last.scores == env.scores()
        if last.terminated and last.info["phase"] == Phase.BREAK:  # a random DONE: nothing was rebuilt
            assert last.scores.f1b == 0.0
        if last.terminated and last.scores.f1a == 1.0 and last.scores.aed == 0.0:
            solved += 1
            # A random action that changed the scene (its mode differs from the expert's): undone.
            recovered += any(
                s.info["ok"]
                and s.info["mode"] in ("rotate", "translate", "insert", "assemble", "disassemble")
                and s.expert is not None
                and s.action["mode"] != s.expert.action["mode"]
                for s in steps
            )
        if last.gave_up:
            gave_up += 1
            assert not Expert().label(ExpertState.from_env(env), np.random.default_rng(0)).valid
    assert solved >= 5 and recovered >= 1 and gave_up >= 10, (solved, recovered, gave_up)
    env.close()
