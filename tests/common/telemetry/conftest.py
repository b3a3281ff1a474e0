"""Episode logs of real rc-2 episodes (expert, and an expert/random mixture), written once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.policy import ExpertPolicy, Mixture, RandomPolicy
from common.telemetry.mcap_writer import log_episodes
from tests.fakes import FakeRenderer

RUN = {"run_id": "test-run", "config": {"preset": "rc2-cpu", "alpha": 0.5}}


@pytest.fixture(scope="session")
def expert_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three expert episodes: each rebuilds its scene and says done."""
    path = tmp_path_factory.mktemp("logs") / "expert.mcap"
    return log_episodes(
        path, ExpertPolicy(), dataset="rc-2", episodes=3, metadata=RUN, renderer=FakeRenderer()
    )


@pytest.fixture(scope="session")
def mixed_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Six episodes of a 0.5 expert / random mixture: failed actions, give-ups and rebuilds."""
    action_space = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2").action_space
    path = tmp_path_factory.mktemp("logs") / "mixed.mcap"
    policy = Mixture(0.5, RandomPolicy(action_space))
    return log_episodes(
        path, policy, dataset="rc-2", episodes=6, seed0=10, metadata=RUN, renderer=FakeRenderer()
    )
