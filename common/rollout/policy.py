"""Policies over batches of env observations: the expert, uniform random actions, and the alpha mixture."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces

from common.env.spaces import Mode
from common.errors import InstructioNetError
from common.expert.state import ExpertLabel


@dataclass(frozen=True, eq=False)
class PolicyInput:
    """One env's state as a policy sees it.

    Attributes:
        observation: the env's observation dict.
        expert: the expert's label of the same state, or None when the rollout does not label
            (evaluation). Only the expert reads it; a learned policy acts on the observation alone.
    """

    observation: dict[str, Any]
    expert: ExpertLabel | None = None


class Policy(Protocol):
    """Anything that maps a batch of states to one env action each."""

    @property
    def version(self) -> int:
        """The weights version acting (0 for fixed policies); recorded in every Step."""
        ...

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """One action per input, in order."""
        ...


class ExpertPolicy:
    """Acts as the expert's label says (the label's action, drawn among the equally good ones)."""

    version = 0

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """The label's action for each input; needs labelled inputs."""
        actions = []
        for item in batch:
            if item.expert is None:
                raise InstructioNetError(
                    "ExpertPolicy needs labelled inputs (run the rollout with an expert)"
                )
            actions.append(dict(item.expert.action))
        return actions


class RandomPolicy:
    """Uniform over a Dict action space of Discrete and MultiDiscrete fields, drawn from the given rng.

    Args:
        action_space: the env's action space.
        modes: the modes to draw from (default every mode).
    """

    version = 0

    def __init__(self, action_space: spaces.Space[Any], modes: Sequence[Mode] | None = None) -> None:
        if not isinstance(action_space, spaces.Dict):
            raise TypeError(f"RandomPolicy needs a Dict action space, got {action_space}")
        self._fields: dict[str, np.ndarray] = {}
        for key, space in action_space.spaces.items():
            if isinstance(space, spaces.Discrete):
                self._fields[key] = np.array(int(space.n))
            elif isinstance(space, spaces.MultiDiscrete):
                self._fields[key] = np.asarray(space.nvec, dtype=np.int64)
            else:
                raise TypeError(f"RandomPolicy draws Discrete and MultiDiscrete fields, not {key}: {space}")
        self._modes = np.array([int(m) for m in (modes if modes is not None else Mode)], dtype=np.int64)

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """One uniformly random action per input."""
        actions = []
        for _ in batch:
            action: dict[str, Any] = {}
            for key, high in self._fields.items():
                action[key] = rng.integers(high) if high.ndim else int(rng.integers(high))
            action["mode"] = int(self._modes[rng.integers(len(self._modes))])
            actions.append(action)
        return actions


MIXTURE_UNITS = ("step", "episode")
"""What one coin of the Mixture decides: one action, or a whole episode of one env slot."""


class Mixture:
    """The paper's alpha mixture: the expert acts with probability alpha, else `other`.

    Whoever acts, the expert's label is what a rollout records for supervision. `other` is asked only
    for the inputs it acts on, in one batch.

    Per step (the paper's Algorithm 2), a coin is drawn for each action. Per episode, a coin is drawn
    for each slot of the batch (an env of a pool, always in the same order) when it starts an episode,
    and decides who acts for the whole episode; the caller says which slots started anew with
    `restart` (EnvPool ticks keep slot order, and the actor calls it after each tick).

    Args:
        alpha: the expert's share, in [0, 1] (the paper's 0.75; 1 is behaviour cloning).
        other: the policy acting otherwise (the learner, or RandomPolicy for recovery tests).
        expert: the expert policy (default ExpertPolicy()).
        unit: "step" or "episode".
    """

    def __init__(self, alpha: float, other: Policy, expert: Policy | None = None, unit: str = "step") -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        if unit not in MIXTURE_UNITS:
            raise ValueError(f"the mixture's unit must be one of {', '.join(MIXTURE_UNITS)}, got {unit!r}")
        self.alpha = float(alpha)
        self.other = other
        self.expert = expert or ExpertPolicy()
        self.unit = unit
        self._coins: list[bool | None] = []

    @property
    def version(self) -> int:
        """The version of `other`, the policy being trained."""
        return self.other.version

    def restart(self, slots: Sequence[int]) -> None:
        """The episodes of these slots ended: their next actions draw a new coin (per episode only)."""
        for slot in slots:
            if slot < len(self._coins):
                self._coins[slot] = None

    def _use_expert(self, count: int, rng: np.random.Generator) -> list[bool]:
        if self.unit == "step":
            return list(rng.random(count) < self.alpha)
        if len(self._coins) != count:
            self._coins = [None] * count
        fresh = [i for i, coin in enumerate(self._coins) if coin is None]
        for i, draw in zip(fresh, rng.random(len(fresh)) < self.alpha, strict=True):
            self._coins[i] = bool(draw)
        return [bool(coin) for coin in self._coins]

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """The coins (drawn first, in order), then the expert's or the other's action."""
        use_expert = self._use_expert(len(batch), rng)
        mine = [item for item, e in zip(batch, use_expert, strict=True) if not e]
        theirs = iter(self.other.act(mine, rng) if mine else [])
        expert = iter(self.expert.act([item for item, e in zip(batch, use_expert, strict=True) if e], rng))
        return [next(expert) if e else next(theirs) for e in use_expert]
