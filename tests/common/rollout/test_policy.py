"""Policies: the expert acts on its label, random actions are valid space members, the mixture's share."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pytest

from common.env.spaces import Mode, action_space, blank_action
from common.errors import InstructioNetError
from common.expert.state import ExpertLabel
from common.rollout.policy import ExpertPolicy, Mixture, PolicyInput, RandomPolicy

SPACE = action_space(128, 128, 68, 6)


def _label(mode: Mode) -> ExpertLabel:
    mask = np.zeros((128, 128), bool)
    return ExpertLabel(True, mode.name.lower(), blank_action(mode), mask, mask)


class Counting:
    """A policy that answers PUSH and records the batch sizes it was asked for."""

    version = 7

    def __init__(self) -> None:
        self.batches: list[int] = []

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        self.batches.append(len(batch))
        return [blank_action(Mode.PUSH) for _ in batch]


def test_expert_policy_copies_the_labels_action() -> None:
    label = _label(Mode.DONE)
    (action,) = ExpertPolicy().act([PolicyInput({}, label)], np.random.default_rng(0))
    assert action == label.action and action is not label.action


def test_expert_policy_refuses_unlabelled_inputs() -> None:
    with pytest.raises(InstructioNetError, match="labelled"):
        ExpertPolicy().act([PolicyInput({})], np.random.default_rng(0))


def test_random_actions_are_members_of_the_space_and_reproducible() -> None:
    policy = RandomPolicy(SPACE)
    batch = [PolicyInput({})] * 200
    first = policy.act(batch, np.random.default_rng(3))
    again = policy.act(batch, np.random.default_rng(3))
    for a, b in zip(first, again, strict=True):
        assert SPACE.contains(a)
        assert a["mode"] == b["mode"] and np.array_equal(a["click"], b["click"])
    assert {a["mode"] for a in first} == set(range(len(Mode)))


def test_random_policy_can_be_limited_to_some_modes() -> None:
    policy = RandomPolicy(SPACE, modes=[Mode.ROTATE, Mode.TRANSLATE])
    modes = {a["mode"] for a in policy.act([PolicyInput({})] * 50, np.random.default_rng(0))}
    assert modes == {Mode.ROTATE, Mode.TRANSLATE}


def test_mixture_takes_the_expert_with_probability_alpha_and_batches_the_other() -> None:
    other = Counting()
    mixture = Mixture(0.75, other)
    batch = [PolicyInput({}, _label(Mode.DONE)) for _ in range(4000)]
    actions = mixture.act(batch, np.random.default_rng(0))
    share = np.mean([a["mode"] == Mode.DONE for a in actions])
    assert share == pytest.approx(0.75, abs=0.03)
    assert other.batches == [sum(a["mode"] == Mode.PUSH for a in actions)]  # one call, only its inputs
    assert mixture.version == 7


@pytest.mark.parametrize("alpha, mode", [(1.0, Mode.DONE), (0.0, Mode.PUSH)])
def test_mixture_extremes(alpha: float, mode: Mode) -> None:
    actions = Mixture(alpha, Counting()).act(
        [PolicyInput({}, _label(Mode.DONE))] * 20, np.random.default_rng(1)
    )
    assert all(a["mode"] == mode for a in actions)


def test_mixture_rejects_alpha_outside_the_unit_interval() -> None:
    with pytest.raises(ValueError, match="alpha"):
        Mixture(1.5, Counting())


def test_a_per_episode_mixture_keeps_each_slots_coin_until_it_restarts() -> None:
    mixture = Mixture(0.5, Counting(), unit="episode")
    batch = [PolicyInput({}, _label(Mode.DONE)) for _ in range(64)]
    rng = np.random.default_rng(2)
    first = [a["mode"] for a in mixture.act(batch, rng)]
    assert Mode.DONE in first and Mode.PUSH in first  # both kinds of slot
    for _ in range(5):  # no episode ended: every slot keeps its actor
        assert [a["mode"] for a in mixture.act(batch, rng)] == first
    mixture.restart(range(64))
    redrawn = [[a["mode"] for a in mixture.act(batch, rng)] for _ in range(2)]
    assert redrawn[0] == redrawn[1] and redrawn[0] != first
    mixture.restart([3])
    assert [a["mode"] for a in mixture.act(batch, rng)][:3] == redrawn[0][:3]  # only slot 3 redraws


def test_a_mixture_of_an_unknown_unit_is_refused() -> None:
    with pytest.raises(ValueError, match="unit"):
        Mixture(0.5, Counting(), unit="batch")
