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


class Mixture:
    """The paper's alpha mixture: each action is the expert's with probability alpha, else `other`'s.

    Whoever acts, the expert's label is what a rollout records for supervision. `other` is asked only
    for the inputs it acts on, in one batch.

    Args:
        alpha: the expert's share, in [0, 1] (the paper's 0.75; 1 is behaviour cloning).
        other: the policy acting otherwise (the learner, or RandomPolicy for recovery tests).
        expert: the expert policy (default ExpertPolicy()).
    """

    def __init__(self, alpha: float, other: Policy, expert: Policy | None = None) -> None:
        if not 0.0 <= alpha <= 1.0:
            raise ValueError(f"alpha must be in [0, 1], got {alpha}")
        self.alpha = float(alpha)
        self.other = other
        self.expert = expert or ExpertPolicy()

    @property
    def version(self) -> int:
        """The version of `other`, the policy being trained."""
        return self.other.version

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """A coin per input (drawn first, in order), then the expert's or the other's action."""
        use_expert = rng.random(len(batch)) < self.alpha
        mine = [item for item, e in zip(batch, use_expert, strict=True) if not e]
        theirs = iter(self.other.act(mine, rng) if mine else [])
        expert = iter(self.expert.act([item for item, e in zip(batch, use_expert, strict=True) if e], rng))
        return [next(expert) if e else next(theirs) for e in use_expert]
