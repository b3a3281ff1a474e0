"""The held-out probe: a fixed set of expert states of test scenes, and per-head accuracies on it."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from common.data.writer import write_dataset
from common.policy.network import HEADS, InstructioNet
from common.train.config import TrainConfigError, train_preset
from common.train.model import policy_config_for
from common.train.probe import HeldOutProbe, accuracy_interval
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
    assert found["heldout/rows/mode"] == 40  # every state reads the mode
    assert all(0 < found[f"heldout/rows/{h}"] <= 40 for h in heads)


def test_the_accuracy_interval_is_wilsons() -> None:
    low, high = accuracy_interval(0.9, 47)  # about the rc2-cpu probe's colour: 47 inserts
    assert low == pytest.approx(0.7819, abs=1e-4) and high == pytest.approx(0.9576, abs=1e-4)
    low, high = accuracy_interval(1.0, 10)
    assert high == pytest.approx(1.0) and low == pytest.approx(0.7225, abs=1e-4)  # not [1, 1]
    assert accuracy_interval(0.0, 10)[0] == pytest.approx(0.0, abs=1e-12)
    narrow, wide = accuracy_interval(0.9, 376), accuracy_interval(0.9, 47)
    assert narrow[1] - narrow[0] < (wide[1] - wide[0]) / 2  # 8x the states: under half the width
    for accuracy, rows in ((0.5, 0), (1.5, 10), (-0.1, 10)):
        with pytest.raises(ValueError, match="an interval needs"):
            accuracy_interval(accuracy, rows)


def test_an_empty_test_split_is_an_error_at_start(tmp_path: Path) -> None:
    json_path = write_dataset("rc-2", tmp_path / "data", {"train": 2, "test": 0})
    config = train_preset("rc2-cpu", env={"dataset_path": str(json_path)})
    with pytest.raises(TrainConfigError, match="test split is empty"):
        HeldOutProbe(config, 8, FakeRenderer)
    with pytest.raises(TrainConfigError, match="at least one state"):
        HeldOutProbe(train_preset("rc2-cpu"), 0, FakeRenderer)
