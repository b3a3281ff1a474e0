"""bench.replay's torchrl side: the raw tensors a PyTorch user stores, and a clear line without torchrl."""

from __future__ import annotations

import importlib.util

import pytest
import torch

from bench import replay
from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy
from common.train.transitions import LABEL_FIELDS, batch_from_steps
from tests.fakes import FakeRenderer


def test_raw_tensors_are_one_row_per_transition_with_images_labels_and_masks() -> None:
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    steps = list(run_episode(env, ExpertPolicy(), seed=0, index=0, episode_id=0))
    columns = replay.raw_tensors(batch_from_steps("a", 0, steps))
    rows = len(steps)
    assert columns["image"].shape == columns["target_image"].shape == (rows, 128, 128, 3)
    assert columns["image"].dtype == torch.uint8
    assert columns["click_mask"].shape == (rows, 128, 128) and columns["click_mask"].dtype == torch.bool
    assert columns["click"].shape == columns["release"].shape == (rows, 2)
    for key in (*LABEL_FIELDS, "phase"):
        assert columns[key].shape == (rows,) and columns[key].dtype == torch.int64
    assert bool(columns["done"][-1]) and not bool(columns["done"][0])
    assert int(columns["mode"][0]) == steps[0].expert.action["mode"]
    assert bool(columns["click_mask"][0].any()) == bool(steps[0].expert.click_mask.any())


def test_without_torchrl_the_comparison_is_left_out_and_said(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *rest: None if name == "torchrl" else real(name, *rest)
    )
    with replay.torchrl_peers([]) as peers:
        assert peers == {}
    assert "torchrl is not installed (`make bench-deps`)" in capsys.readouterr().out
