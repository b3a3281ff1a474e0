"""Gymnasium Break-and-Make env; importing this package registers InstructioNet/BreakAndMake-v0."""

from __future__ import annotations

import gymnasium as gym

ENV_ID = "InstructioNet/BreakAndMake-v0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="common.env.break_and_make:BreakAndMakeEnv")
