"""Weights on the wire: the round trip, and configs that do not fit their tensors refused unbuilt."""

from __future__ import annotations

import json
import resource
from dataclasses import replace

import pytest
import torch

from common.errors import WireError
from common.policy.config import preset
from common.policy.network import InstructioNet
from common.policy.weights import MAX_BLOCKS, load_into, to_model, to_weights


def test_a_model_round_trips_with_its_config() -> None:
    torch.manual_seed(0)
    model = InstructioNet(preset("tiny", release_scale=2))
    again = to_model(to_weights(model, "learner", 3))
    assert again.config == model.config and not again.training
    for name, tensor in model.state_dict().items():
        assert torch.equal(again.state_dict()[name], tensor), name
    other = InstructioNet(preset("tiny"))
    with pytest.raises(WireError, match="another policy config"):
        load_into(other, to_weights(model, "learner", 4))


@pytest.mark.parametrize("field", ["width", "release_scale"])
def test_a_config_far_bigger_than_its_tensors_is_refused_without_allocating_it(field: str) -> None:
    weights = to_weights(InstructioNet(preset("tiny")), "forger", 1)
    config = json.loads(weights.config)
    # width 2**20 would be about 10**13 parameters; release_scale 4096 a 65,536-channel decoder.
    config[field] = 1 << 20 if field == "width" else 4096
    weights = replace(weights, config=json.dumps(config))
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(WireError, match="have shape"):
        to_model(weights)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # KiB: nothing built


def test_a_config_of_too_many_blocks_is_refused_before_building() -> None:
    weights = to_weights(InstructioNet(preset("tiny")), "forger", 1)
    config = json.loads(weights.config)
    config["blocks"] = MAX_BLOCKS + 1
    weights = replace(weights, config=json.dumps(config))
    with pytest.raises(WireError, match=f"at most {MAX_BLOCKS}"):
        to_model(weights)


def test_a_config_that_is_not_a_policy_config_is_a_bad_field() -> None:
    weights = to_weights(InstructioNet(preset("tiny")), "forger", 1)
    weights = replace(weights, config=json.dumps({"blocks": 4, "colour": 3}))
    with pytest.raises(WireError, match="not a policy config"):
        to_model(weights)
