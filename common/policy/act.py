"""LearnedPolicy: the network as a rollout Policy, turning its choices into valid env actions."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from common.env.spaces import MODE_KEYS, Mode, blank_action
from common.policy.network import Choices, InstructioNet
from common.policy.obs import observation_tensors
from common.rollout.policy import PolicyInput


def to_actions(choices: Choices) -> list[dict[str, Any]]:
    """One env action per row: the fields its mode reads from `choices`, every other field neutral."""
    columns = {name: value.cpu().numpy() for name, value in vars(choices).items()}
    actions = []
    for row, mode_value in enumerate(columns["mode"]):
        mode = Mode(int(mode_value))
        fields: dict[str, Any] = {}
        for key in MODE_KEYS[mode]:
            value = columns[key][row]
            fields[key] = value.astype(np.int64) if value.ndim else int(value)
        actions.append(blank_action(mode, **fields))
    return actions


class LearnedPolicy:
    """Acts with an InstructioNet (`common.rollout.policy.Policy`), on the observations alone.

    Args:
        model: the network; its train/eval mode is restored after each act().
        device: where inference runs (the model's device).
        sample: draw every head from its distribution (training rollouts; the paper's eval_mode=sample),
            else take each head's argmax.
        version: the weights version, recorded in every Step; set it when new weights are loaded.
    """

    def __init__(
        self, model: InstructioNet, device: torch.device | str = "cpu", *, sample: bool, version: int = 0
    ) -> None:
        self.model = model
        self.device = torch.device(device)
        self.sample = sample
        self.version = version

    def act(self, batch: Sequence[PolicyInput], rng: np.random.Generator) -> list[dict[str, Any]]:
        """One valid env action per input, in one batched inference.

        With `sample`, a torch generator seeded from `rng` draws the heads, so a rollout's seed
        fixes the actions (on the same device and torch build); argmax draws nothing from `rng`.
        """
        if not batch:
            return []
        config = self.model.config
        obs = observation_tensors(
            [item.observation for item in batch],
            image_size=config.image_size,
            recolor=config.recolor,
            device=self.device,
        )
        generator = None
        if self.sample:
            generator = torch.Generator(device=self.device)
            generator.manual_seed(int(rng.integers(2**63 - 1)))
        # Switching modes walks every module (6% of an actor's tick when done at each act): only a
        # model in training mode (the one-process Trainer's) is switched, and then switched back.
        training = self.model.training
        if training:
            self.model.eval()
        try:
            with torch.inference_mode():
                choices = self.model.choose(obs, sample=self.sample, generator=generator)
        finally:
            if training:
                self.model.train()
        return to_actions(choices)
