"""The Break-and-Make env: gymnasium contract, determinism, robustness, and every primitive's semantics."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import common.env  # noqa: F401  (registers the env id)
from common.bricks.catalog import shape_by_name
from common.env.break_and_make import BreakAndMakeEnv
from common.env.cursor import snap_pixels
from common.env.spaces import Mode, Phase, blank_action, translation, translation_index
from tests.fakes import tower

pytestmark = pytest.mark.egl


def _env(**options: Any) -> BreakAndMakeEnv:
    return BreakAndMakeEnv(**{"snap_maps": True, "assemblies": True, **options})


def _pixel(
    obs: dict[str, Any], instance: int, stud: bool, exclude: set[int] = frozenset()
) -> tuple[int, np.ndarray]:
    """(snap id, pixel) of some visible snap of an instance in the stud or anti-stud map."""
    snap_map = obs["pos_snaps" if stud else "neg_snaps"]
    for snap in np.unique(snap_map[..., 1][snap_map[..., 0] == instance]).tolist():
        if snap in exclude:
            continue
        return snap, snap_pixels(snap_map, instance, snap)[0]
    raise AssertionError(f"no visible {'stud' if stud else 'anti-stud'} of instance {instance}")


def test_registered_and_check_env_passes() -> None:
    env = gym.make("InstructioNet/BreakAndMake-v0", dataset="rc-2")
    check_env(env.unwrapped)
    env.close()


@pytest.mark.parametrize(
    "options",
    [
        {"snap_maps": True, "assemblies": True},
        {"selective_modification": True},
        {"camera_motion": True, "dataset": "rc-4"},
    ],
)
def test_check_env_with_options(options: dict[str, Any]) -> None:
    env = BreakAndMakeEnv(**options)
    check_env(env)
    env.close()


def test_same_seed_gives_identical_observations_for_200_random_steps() -> None:
    envs = [_env(dataset="rc-4", camera_motion=True) for _ in range(2)]
    obs = [env.reset(seed=7)[0] for env in envs]
    for env in envs:
        env.action_space.seed(3)
    for _ in range(200):
        steps = [env.step(env.action_space.sample()) for env in envs]
        for key in ("image", "target_image", "pos_snaps", "neg_snaps"):
            np.testing.assert_array_equal(steps[0][0][key], steps[1][0][key])
        assert steps[0][1:4] == steps[1][1:4]
        if steps[0][2] or steps[0][3]:
            obs = [env.reset(seed=11)[0] for env in envs]
    np.testing.assert_array_equal(obs[0]["image"], obs[1]["image"])
    for env in envs:
        env.close()


def test_random_actions_never_raise_and_stay_in_the_observation_space() -> None:
    total = 0
    for dataset, steps in (("rc-2", 3000), ("rc-4", 3000), ("rc-8", 4000)):
        env = _env(dataset=dataset, max_steps=200)
        env.action_space.seed(0)
        env.reset(seed=1)
        for _ in range(steps):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            total += 1
            assert np.isfinite(reward)
            assert isinstance(info["ok"], bool) and isinstance(info["reason"], str)
            if terminated or truncated:
                assert env.observation_space.contains(obs)
                env.reset()
        assert env.observation_space.contains(obs)
        env.close()
    assert total == 10_000


@pytest.mark.parametrize(
    "action",
    [
        {},
        {"mode": 99},
        {"mode": "rotate"},
        {"mode": int(Mode.INSERT)},
        blank_action(Mode.INSERT, shape=10_000),
        blank_action(Mode.INSERT, shape=1, color=-1),
        blank_action(Mode.DISASSEMBLE, click=np.array([500, -3])),
        blank_action(Mode.DISASSEMBLE, click="not a pixel"),
        blank_action(Mode.ROTATE, rotation=57),
        blank_action(Mode.TRANSLATE, translation=-1),
        blank_action(Mode.ASSEMBLE, button=7),
    ],
)
def test_malformed_actions_fail_cleanly_and_change_nothing(action: dict[str, Any]) -> None:
    env = _env()
    env.reset(seed=0)
    before = env.scene.assembly()
    _, reward, terminated, _, info = env.step(action)
    assert not info["ok"] and info["reason"]
    assert reward == 0.0 and not terminated
    assert env.scene.assembly().equals(before)
    env.close()


def test_disassemble_blocked_by_a_brick_on_top_changes_nothing() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    snap, pixel = _pixel(obs, 1, stud=False)  # the bottom brick's anti-stud: it would slide up
    before = env.scene.assembly()
    obs2, _, _, _, info = env.step(blank_action(Mode.DISASSEMBLE, button=0, click=pixel))
    assert not info["ok"] and info["code"] == "blocked" and "brick 2" in info["reason"]
    assert env.scene.assembly().equals(before)
    np.testing.assert_array_equal(obs2["image"], obs["image"])
    env.close()


def test_disassemble_the_top_brick_succeeds() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, pixel = _pixel(obs, 2, stud=False)
    obs2, _, _, _, info = env.step(blank_action(Mode.DISASSEMBLE, button=0, click=pixel))
    assert info["ok"], info["reason"]
    assert 2 not in env.scene and len(env.scene) == 1
    assert not np.array_equal(obs2["image"], obs["image"])
    env.close()


def test_click_on_background_fails() -> None:
    env = _env()
    env.reset(options={"scene": tower()})
    _, _, _, _, info = env.step(blank_action(Mode.DISASSEMBLE, click=np.array([0, 0])))
    assert not info["ok"] and info["code"] == "no_snap"
    env.close()


def test_insert_then_assemble_onto_thetower() -> None:
    env = _env()
    env.reset(options={"scene": tower()})
    plate = shape_by_name("plate_2x2")
    obs, _, _, _, info = env.step(blank_action(Mode.INSERT, shape=plate.class_id, color=2))
    assert info["ok"], info["reason"]
    new = max(i.id for i in env.scene.instances())
    assert env.scene[new].color == env.colors[2]
    assert env.scene[new].bounds[0, 1] > env.scene[2].bounds[1, 1]  # floating above
    assert not env.scene.connections.neighbours(new)
    _, click = _pixel(obs, new, stud=False)
    _, release = _pixel(obs, 2, stud=True)
    _, _, _, _, info = env.step(blank_action(Mode.ASSEMBLE, button=0, click=click, release=release))
    assert info["ok"], info["reason"]
    assert env.scene.connections.neighbours(new) == {2}
    env.close()


def test_assemble_release_on_background_lifts_the_brick() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, click = _pixel(obs, 2, stud=False)
    _, _, _, _, info = env.step(blank_action(Mode.ASSEMBLE, button=0, click=click, release=np.array([0, 0])))
    assert info["ok"], info["reason"]
    assert env.scene[2].pose[1, 3] > 24.0 and not env.scene.connections.neighbours(2)
    env.close()


def test_rotate_turns_the_top_brick_about_its_snap() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, pixel = _pixel(obs, 2, stud=False)
    before = env.scene[2].pose.copy()
    for rotation in range(1, 24):
        _, _, _, _, info = env.step(blank_action(Mode.ROTATE, button=0, click=pixel, rotation=rotation))
        if info["ok"]:
            break
    assert info["ok"], info["reason"]
    after = env.scene[2].pose
    assert not np.allclose(after[:3, :3], before[:3, :3])
    assert set(np.unique(np.abs(np.round(after[:3, :3], 9)))) <= {0.0, 1.0}
    env.close()


def test_rotate_identity_is_rejected() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, pixel = _pixel(obs, 2, stud=False)
    _, _, _, _, info = env.step(blank_action(Mode.ROTATE, button=0, click=pixel, rotation=0))
    assert not info["ok"] and info["code"] == "bad_action"
    env.close()


def test_translate_moves_along_the_camera_aligned_axis() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, pixel = _pixel(obs, 2, stud=False)
    frame = env.camera.axis_frame()
    before = env.scene[2].pose[:3, 3].copy()
    index = translation_index(1, 8.0)  # camera-aligned "up" by one plate
    _, _, _, _, info = env.step(blank_action(Mode.TRANSLATE, button=0, click=pixel, translation=index))
    assert info["ok"], info["reason"]
    np.testing.assert_allclose(env.scene[2].pose[:3, 3] - before, frame[:, 1] * 8.0)
    env.close()


def test_translate_into_a_brick_fails() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, pixel = _pixel(obs, 2, stud=False)
    down = translation_index(1, -8.0)
    _, _, _, _, info = env.step(blank_action(Mode.TRANSLATE, button=0, click=pixel, translation=down))
    assert not info["ok"] and info["code"] == "blocked"
    env.close()


def test_translation_indices_round_trip() -> None:
    seen = {translation(i) for i in range(30)}
    assert len(seen) == 30
    for i in range(30):
        assert translation_index(*translation(i)) == i


def test_push_pop_and_phase_semantics() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    assert len(env.stack) == 1
    np.testing.assert_array_equal(obs["target_image"], obs["image"])  # the stack starts with the model
    _, pixel = _pixel(obs, 2, stud=False)
    obs, _, _, _, _ = env.step(blank_action(Mode.DISASSEMBLE, button=0, click=pixel))
    assert not np.array_equal(obs["target_image"], obs["image"])
    obs, _, _, _, info = env.step(blank_action(Mode.PUSH))
    assert info["ok"] and len(env.stack) == 2
    np.testing.assert_array_equal(obs["target_image"], obs["image"])
    assert obs["target_assembly"]["shape"][1] > 0 and obs["target_assembly"]["shape"][2] == 0
    obs, reward, _, _, info = env.step(blank_action(Mode.PHASE))
    assert info["ok"] and obs["phase"] == Phase.MAKE and len(env.scene) == 0 and reward == 0.0
    assert obs["image"].std(axis=(0, 1)).max() == 0  # an empty scene is plain background
    _, _, _, _, info = env.step(blank_action(Mode.PHASE))
    assert not info["ok"] and info["code"] == "wrong_phase"
    for expected in (1, 0):
        obs, _, _, _, info = env.step(blank_action(Mode.POP))
        assert info["ok"] and len(env.stack) == expected
    assert not obs["target_image"].any()  # an empty stack shows zeros
    _, _, _, _, info = env.step(blank_action(Mode.POP))
    assert not info["ok"] and info["code"] == "empty_stack"
    _, _, terminated, truncated, info = env.step(blank_action(Mode.DONE))
    assert info["ok"] and terminated and not truncated
    env.close()


def test_make_phase_rewards_sum_to_one_for_a_perfect_rebuild() -> None:
    env = _env()
    obs, _ = env.reset(options={"scene": tower()})
    _, pixel = _pixel(obs, 2, stud=False)
    rewards = [env.step(blank_action(Mode.DISASSEMBLE, button=0, click=pixel))[1]]
    obs, _, _, _, _ = env.step(blank_action(Mode.PUSH))
    _, pixel = _pixel(obs, 1, stud=False)
    rewards.append(env.step(blank_action(Mode.DISASSEMBLE, button=0, click=pixel))[1])
    rewards.append(env.step(blank_action(Mode.PHASE))[1])
    assert rewards == [0.0, 0.0, 0.0]
    brick = shape_by_name("brick_2x4").class_id
    red, blue = env.colors.index(4), env.colors.index(1)
    obs, r1, _, _, info = env.step(blank_action(Mode.INSERT, shape=brick, color=red))  # lands at the origin
    assert info["ok"] and np.allclose(env.scene[1].pose, np.eye(4))
    obs, r2, _, _, info = env.step(blank_action(Mode.INSERT, shape=brick, color=blue))
    assert info["ok"]
    _, click = _pixel(obs, 2, stud=False)
    # Release on the stud under the one clicked: the same lattice position one brick lower.
    click_snap = int(obs["neg_snaps"][click[0], click[1], 1])
    target_stud = click_snap - 8  # brick_2x4: studs 0..7, anti-studs 8..15 at the same (x, z)
    release = snap_pixels(obs["pos_snaps"], 1, target_stud)[0]
    _, r3, _, _, info = env.step(blank_action(Mode.ASSEMBLE, button=0, click=click, release=release))
    assert info["ok"], info["reason"]
    assert sum([r1, r2, r3]) == pytest.approx(1.0)
    env.close()


def test_truncation_rules() -> None:
    env = _env(max_steps=5, max_steps_without_instruction=None)
    env.reset(seed=0)
    flags = [env.step(blank_action(Mode.POP))[3] for _ in range(5)]
    assert flags == [False, False, False, False, True]
    env = _env(max_steps_without_instruction=2)
    env.reset(seed=0)
    flags = [env.step(blank_action(Mode.DISASSEMBLE))[3] for _ in range(3)]
    assert flags == [False, False, True]
    env = _env(max_steps_unchanged=2, max_steps_without_instruction=None)
    env.reset(seed=0)
    flags = [env.step(blank_action(Mode.DISASSEMBLE))[3] for _ in range(2)]
    assert flags == [False, True]
    env.close()


def test_selective_modification_recolors_the_target() -> None:
    env = _env(selective_modification=True, dataset="rc-4")
    obs, _ = env.reset(seed=5)
    src, dst = (int(v) for v in obs["recolor"])
    assert src != dst
    initial = env.initial_assembly
    ids = initial.instance_ids
    assert (initial.color[ids] == env.colors[src]).any()
    target = env.target_assembly
    assert not (target.color[ids] == env.colors[src]).any()
    np.testing.assert_array_equal(
        target.color[ids] == env.colors[dst],
        (initial.color[ids] == env.colors[src]) | (initial.color[ids] == env.colors[dst]),
    )
    env.close()


def test_bad_config_raises_a_clear_error() -> None:
    with pytest.raises(ValueError, match="split"):
        BreakAndMakeEnv(split="everything")
    with pytest.raises(Exception, match="no-such-dataset"):
        BreakAndMakeEnv(dataset="no-such-dataset")
