"""The evaluator tests' tiny policy: an untrained InstructioNet of the rc2-cpu preset, as Weights."""

from __future__ import annotations

from collections.abc import Callable, Iterator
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
def one_thread() -> Iterator[None]:
    """Inference on one torch thread, as the evaluator runs by default (restored after each test).

    On busy shared cores torch's default two threads were measured 10x slower for this tiny model.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="session")
def tiny_model() -> InstructioNet:
    torch.manual_seed(0)
    return InstructioNet(policy_config_for(train_preset("rc2-cpu"))).eval()


@pytest.fixture(scope="session")
def weights_of(tiny_model: InstructioNet) -> Callable[[int], Weights]:
    """A factory: the tiny model's Weights with the version it is given."""
    base = to_weights(tiny_model, LEARNER, 0)
    return lambda version: replace(base, policy_version=version)
