"""The learner step: AdamW over InstructioNet with clipping and the lr cut, one batch at a time."""

from __future__ import annotations

from contextlib import nullcontext

import torch

from common.policy.batch import PolicyBatch
from common.policy.losses import compute_loss
from common.policy.network import InstructioNet
from common.train.config import TrainConfig


class Learner:
    """Owns the optimiser; `step` trains on one batch and returns what a trainer logs.

    Weight decay applies to matrices only (not to biases, norms, embeddings of one row or positions:
    decaying those only fights the data). On CUDA the forward and backward run in bfloat16 autocast.

    Args:
        model: the network, on `device`.
        config: optimiser settings (lr, betas, weight_decay, grad_clip, lr cut).
        device: where the batches and the model live.
    """

    def __init__(self, model: InstructioNet, config: TrainConfig, device: torch.device | str = "cpu") -> None:
        self.model = model
        self.config = config
        self.device = torch.device(device)
        decay: list[torch.nn.Parameter] = []
        other: list[torch.nn.Parameter] = []
        for name, parameter in model.named_parameters():
            (decay if parameter.ndim >= 2 and "positions" not in name else other).append(parameter)
        self.optimizer = torch.optim.AdamW(
            [{"params": decay, "weight_decay": config.weight_decay}, {"params": other, "weight_decay": 0.0}],
            lr=config.lr,
            betas=config.betas,
        )
        self.steps = 0

    def lr_at(self, frames: int) -> float:
        """The paper's schedule: constant, cut once after `lr_cut_frames` env steps."""
        cut = self.config.lr_cut_frames
        return self.config.lr_after_cut if cut is not None and frames >= cut else self.config.lr

    def step(self, batch: PolicyBatch, frames: int) -> dict[str, float]:
        """One AdamW step on `batch` at `frames` env steps into the run; loss, accuracies, grad norm, lr."""
        lr = self.lr_at(frames)
        for group in self.optimizer.param_groups:
            group["lr"] = lr
        self.model.train()
        autocast = (
            torch.autocast("cuda", dtype=torch.bfloat16) if self.device.type == "cuda" else nullcontext()
        )
        with autocast:
            out = compute_loss(self.model, batch.to(self.device))
        self.optimizer.zero_grad(set_to_none=True)
        out.total.backward()
        norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.config.grad_clip)
        self.optimizer.step()
        self.steps += 1
        return {**out.metrics(), "grad_norm": float(norm), "lr": lr}
