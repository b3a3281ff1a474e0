"""The held-out probe: a fixed set of expert states of test scenes, and per-head accuracies on it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from common.data.writer import write_dataset
from common.policy.network import HEADS, InstructioNet
from common.train.config import TrainConfigError, train_preset
from common.train.model import policy_config_for
from common.train.probe import HeldOutProbe
from tests.fakes import FakeRenderer


def test_the_probe_holds_test_states_and_measures_every_head_it_can() -> None:
    config = train_preset("rc2-cpu")
    probe = HeldOutProbe(config, 40, FakeRenderer)
    assert len(probe) == 40 and probe.episodes >= 2
    again = HeldOutProbe(config, 40, FakeRenderer)
    assert [t.image for t in again.batch.transitions] == [t.image for t in probe.batch.transitions]  # fixed
    torch.manual_seed(0)
    model = InstructioNet(policy_config_for(config)).train()
    found = probe.measure(model)
    assert model.training  # measured in eval mode, then put back
    heads = {name.removeprefix("heldout/accuracy/") for name in found if name.startswith("heldout/accuracy/")}
    assert {"mode", "shape", "color", "click"} <= heads <= set(HEADS)
    assert all(0.0 <= found[f"heldout/accuracy/{h}"] <= 1.0 for h in heads) and found["heldout/loss"] > 0


def test_an_empty_test_split_is_an_error_at_start(tmp_path: Path) -> None:
    json_path = write_dataset("rc-2", tmp_path / "data", {"train": 2, "test": 0})
    config = train_preset("rc2-cpu", env={"dataset_path": str(json_path)})
    with pytest.raises(TrainConfigError, match="test split is empty"):
        HeldOutProbe(config, 8, FakeRenderer)
    with pytest.raises(TrainConfigError, match="at least one state"):
        HeldOutProbe(train_preset("rc2-cpu"), 0, FakeRenderer)
