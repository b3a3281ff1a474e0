"""The tiny preset memorises a fixed batch of expert transitions: every head and both cursors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from common.env.spaces import MODE_KEYS, Mode
from common.policy.act import LearnedPolicy
from common.policy.batch import collate
from common.policy.config import preset
from common.policy.losses import compute_loss
from common.policy.network import InstructioNet
from common.rollout.policy import PolicyInput
from common.wire.messages import TransitionBatch


@pytest.mark.slow
def test_tiny_memorises_a_batch_of_expert_transitions(transitions: list, wire: TransitionBatch) -> None:
    torch.manual_seed(0)
    config = preset("tiny")
    model = InstructioNet(config)
    batch = collate(wire.transitions, wire.instructions, config)
    optimizer = torch.optim.AdamW(model.parameters(), lr=5e-4, weight_decay=0.0)
    first = compute_loss(model, batch).total.item()
    for _ in range(200):  # about 80 steps suffice; each takes ~0.3 s on one core
        out = compute_loss(model, batch)
        if min(out.accuracy.values()) == 1.0:
            break
        optimizer.zero_grad()
        out.total.backward()
        optimizer.step()
    assert out.accuracy == dict.fromkeys(out.accuracy, 1.0), out.metrics()
    assert out.total.item() < first / 4
    # Acting (argmax, no teacher forcing) reproduces the expert: the same fields, clicks inside the masks.
    actions = LearnedPolicy(model, sample=False).act(
        [PolicyInput(observation) for observation, _ in transitions], np.random.default_rng(0)
    )
    for action, (_, label) in zip(actions, transitions, strict=True):
        mode = Mode(label.action["mode"])
        assert action["mode"] == mode
        for key in MODE_KEYS[mode]:
            if key == "click":
                assert label.click_mask[tuple(action["click"])]
            elif key == "release":
                assert label.release_mask[tuple(action["release"])]
            else:
                assert action[key] == label.action[key], key
