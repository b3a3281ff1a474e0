"""ExpertWrapper: adds the expert's label for the new state to `info["expert"]` on reset and step."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from common.env.break_and_make import BreakAndMakeEnv
from common.env.seeding import episode_rng
from common.expert.expert import Expert
from common.expert.state import ExpertLabel, ExpertState


class ExpertWrapper(gym.Wrapper[dict[str, Any], dict[str, Any], dict[str, Any], dict[str, Any]]):
    """Labels every state an episode reaches, whoever acts (LTRON's BuildStepExpert wrapper).

    Args:
        env: a BreakAndMakeEnv (possibly wrapped).
        truncate_invalid: truncate the episode when the expert gives up (LTRON's truncate_no_expert,
            used in training).

    Example:
        env = ExpertWrapper(BreakAndMakeEnv(dataset="rc-4"))
        obs, info = env.reset(seed=0)
        while True:
            label = info["expert"]
            obs, reward, terminated, truncated, info = env.step(label.action)
            if terminated or truncated:
                break
    """

    def __init__(self, env: gym.Env[dict[str, Any], dict[str, Any]], truncate_invalid: bool = False) -> None:
        super().__init__(env)
        if not isinstance(env.unwrapped, BreakAndMakeEnv):
            raise TypeError(f"ExpertWrapper needs a BreakAndMakeEnv, got {type(env.unwrapped).__name__}")
        self.expert = Expert()
        self.truncate_invalid = truncate_invalid
        self._rng = np.random.default_rng()

    def _label(self) -> ExpertLabel:
        env = self.env.unwrapped
        assert isinstance(env, BreakAndMakeEnv)
        return self.expert.label(ExpertState.from_env(env), self._rng)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """Reset the env and label the first state."""
        obs, info = self.env.reset(seed=seed, options=options)
        if seed is not None:
            # The rollouts' seeding rule, so that expert choices are reproducible per episode.
            self._rng = episode_rng(seed)
        info["expert"] = self._label()
        return obs, info

    def step(self, action: dict[str, Any]) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Step the env and label the state it reached."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        label = self._label()
        info["expert"] = label
        if self.truncate_invalid and not label.valid and not (terminated or truncated):
            truncated = True
            env = self.env.unwrapped
            assert isinstance(env, BreakAndMakeEnv)
            info["scores"] = env.scores().as_dict()  # the env did not end it, so it did not score it
        return obs, float(reward), terminated, truncated, info
