"""LearnedPolicy: valid env actions for every mode, reproducible sampling, the Policy protocol."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.env.spaces import MODE_KEYS, Code, Mode, blank_action
from common.policy.act import LearnedPolicy
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.rollout.episode import run_episode
from common.rollout.policy import Mixture, PolicyInput
from tests.fakes import FakeRenderer


@pytest.fixture
def env() -> Iterator[BreakAndMakeEnv]:
    environment = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2")
    yield environment
    environment.close()


@pytest.fixture
def model() -> InstructioNet:
    torch.manual_seed(0)
    return InstructioNet(preset("tiny"))


def forced(model: InstructioNet, mode: Mode) -> InstructioNet:
    """The model with its mode head biased so that argmax picks `mode`."""
    with torch.no_grad():
        bias = model.heads["mode"][-1].bias
        bias.zero_()
        bias[mode] = 1e3
    return model


@pytest.mark.parametrize("mode", list(Mode))
def test_every_mode_gives_an_action_the_env_accepts(
    env: BreakAndMakeEnv, model: InstructioNet, mode: Mode
) -> None:
    observation, _ = env.reset(seed=0, options={"index": 0})
    for sample in (False, True):
        policy = LearnedPolicy(forced(model, mode), sample=sample)
        (action,) = policy.act([PolicyInput(observation)], np.random.default_rng(0))
        assert set(action) == set(blank_action())
        assert action["mode"] == mode
        for key in ("click", "release"):
            assert action[key].dtype == np.int64 and action[key].shape == (2,)
        *_, info = env.step(action)
        assert info["code"] != Code.BAD_ACTION, info["reason"]
        env.reset(seed=0, options={"index": 0})


def test_fields_the_mode_does_not_read_are_neutral(model: InstructioNet, env: BreakAndMakeEnv) -> None:
    observation, _ = env.reset(seed=0)
    (action,) = LearnedPolicy(forced(model, Mode.INSERT), sample=True).act(
        [PolicyInput(observation)], np.random.default_rng(3)
    )
    neutral = blank_action(Mode.INSERT)
    for key in set(neutral) - set(MODE_KEYS[Mode.INSERT]) - {"mode"}:
        assert np.array_equal(action[key], neutral[key])
    assert 1 <= action["shape"] <= 68 and 0 <= action["color"] < 6


def test_random_weights_play_whole_episodes_without_bad_actions(
    env: BreakAndMakeEnv, model: InstructioNet
) -> None:
    policy = LearnedPolicy(model, sample=True, version=7)
    steps = list(run_episode(env, Mixture(0.5, policy), seed=2, index=2))
    steps += list(run_episode(env, policy, seed=3, index=3, label=False))
    assert all(s.info["code"] != Code.BAD_ACTION for s in steps)
    assert steps[-1].last and all(s.policy_version == 7 for s in steps)


def test_sampling_is_reproducible_from_the_rollout_rng(env: BreakAndMakeEnv, model: InstructioNet) -> None:
    observation, _ = env.reset(seed=0)
    batch = [PolicyInput(observation)] * 16
    policy = LearnedPolicy(model, sample=True)

    def modes(seed: int) -> list[int]:
        return [a["mode"] for a in policy.act(batch, np.random.default_rng(seed))]

    assert modes(5) == modes(5)
    assert len(set(modes(5))) > 1  # random weights: a spread of modes


def test_argmax_draws_nothing_and_restores_the_training_mode(
    env: BreakAndMakeEnv, model: InstructioNet
) -> None:
    observation, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    model.train()
    LearnedPolicy(model, sample=False).act([PolicyInput(observation)], rng)
    assert rng.bit_generator.state == state
    assert model.training
    assert LearnedPolicy(model, sample=False).act([], rng) == []


def test_selective_modification_reads_the_recolor_pair() -> None:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", selective_modification=True)
    torch.manual_seed(0)
    model = InstructioNet(preset("tiny", recolor=True, num_colors=len(env.colors)))
    steps = list(run_episode(env, LearnedPolicy(model, sample=True), seed=1, index=1, label=False))
    env.close()
    assert "recolor" in steps[0].observation
    assert all(s.info["code"] != Code.BAD_ACTION for s in steps)
