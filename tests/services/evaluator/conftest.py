"""The evaluator tests' tiny policy: an untrained InstructioNet of the rc2-cpu preset, as Weights."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import pytest
import torch

from common.policy.network import InstructioNet
from common.policy.weights import to_weights
from common.train.config import train_preset
from common.train.model import policy_config_for
from common.wire.messages import Weights

LEARNER = "learner-test"


@pytest.fixture(autouse=True)
def _one_thread(one_torch_thread: None) -> None:
    """Every test here on one torch thread, as the service runs by default."""


@pytest.fixture(scope="session")
def tiny_model() -> InstructioNet:
    torch.manual_seed(0)
    return InstructioNet(policy_config_for(train_preset("rc2-cpu"))).eval()


@pytest.fixture(scope="session")
def weights_of(tiny_model: InstructioNet) -> Callable[[int], Weights]:
    """A factory: the tiny model's Weights with the version it is given."""
    base = to_weights(tiny_model, LEARNER, 0)
    return lambda version: replace(base, policy_version=version)
