"""Imitation losses: cross-entropy on the heads the expert's mode reads, and the three cursor losses."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import torch
import torch.nn.functional as F

from common.policy.batch import PolicyBatch
from common.policy.config import LOSS_BALANCES, CursorLoss
from common.policy.network import HEADS, PARAMETERS, HeadLogits, InstructioNet, active_heads

MSE_PROBABILITY = 0.999
"""Softmax probability of the one pixel at +c when every other pixel is at -c (paper section 3.5)."""


def mse_constant(pixels: int, probability: float = MSE_PROBABILITY) -> float:
    """The c with exp(c) / (exp(c) + (pixels - 1) exp(-c)) = probability: 8.3 for 128x128."""
    return 0.5 * math.log(probability * (pixels - 1) / (1.0 - probability))


def summed_probability_loss(logits: torch.Tensor, mask: torch.Tensor, dropout: float = 0.0) -> torch.Tensor:
    """Per row, -log of the softmax probability summed over the mask: (B, ...) logits, bool mask -> (B,).

    With `dropout` (training only), each pixel's unnormalised probability is dropped with that chance,
    as ltron-torch does (the 1/(1-p) rescaling cancels in the ratio). A row whose mask would lose every
    pixel keeps all its pixels: its loss would be -log 0 (ltron-torch does not say what it does there).
    """
    flat, hit = logits.flatten(1), mask.flatten(1)
    if dropout:
        kept = torch.rand(flat.shape, device=flat.device) >= dropout
        kept |= ~(kept & hit).any(dim=1, keepdim=True)
        flat = flat.masked_fill(~kept, -math.inf)
    on_mask = flat.masked_fill(~hit, -math.inf).logsumexp(dim=1)
    return flat.logsumexp(dim=1) - on_mask


def binary_cross_entropy_loss(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per row, the mean over pixels of the BCE of each pixel's logit against the mask -> (B,)."""
    flat = logits.flatten(1)
    return F.binary_cross_entropy_with_logits(flat, mask.flatten(1).to(flat.dtype), reduction="none").mean(1)


def constant_regression_loss(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per row, the mean squared error of the logits to +c on the mask and -c elsewhere -> (B,)."""
    flat = logits.flatten(1)
    c = mse_constant(flat.shape[1])
    target = torch.where(mask.flatten(1), c, -c).to(flat.dtype)
    return (flat - target).square().mean(1)


CURSOR_LOSSES = {
    CursorLoss.SUMMED: summed_probability_loss,
    CursorLoss.BCE: binary_cross_entropy_loss,
    CursorLoss.MSE: constant_regression_loss,
}


@dataclass(frozen=True)
class LossOutput:
    """The total loss and what a trainer logs.

    Attributes:
        total: scalar to minimise (`policy_loss`'s `balance` says how the heads are weighed).
        losses: head -> mean loss over the rows where the head is active (0 where none is).
        accuracy: head -> share of active rows where the argmax equals the label (for click and
            release: the argmax pixel lies inside the mask); absent where no row is active.
        counts: head -> rows where the head is active.
    """

    total: torch.Tensor
    losses: dict[str, torch.Tensor]
    accuracy: dict[str, float]
    counts: dict[str, int]

    def metrics(self) -> dict[str, float]:
        """Flat names for logging: loss, loss/HEAD, accuracy/HEAD and count/HEAD."""
        found = {"loss": float(self.total.detach())}
        found |= {f"loss/{head}": float(value.detach()) for head, value in self.losses.items()}
        found |= {f"accuracy/{head}": value for head, value in self.accuracy.items()}
        found |= {f"count/{head}": float(value) for head, value in self.counts.items()}
        return found


def _pixel_hit(logits: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    best = logits.flatten(1).argmax(dim=1)
    return mask.flatten(1).gather(1, best[:, None]).squeeze(1)


def policy_loss(
    logits: HeadLogits,
    batch: PolicyBatch,
    cursor: CursorLoss = CursorLoss.SUMMED,
    cursor_dropout: float = 0.0,
    balance: str = "row",
    weights: Mapping[str, float] | None = None,
) -> LossOutput:
    """Losses of the network's logits against the batch's expert labels.

    Each head counts only on the rows whose expert mode reads it (mode: every row; rotation: ROTATE;
    translation: TRANSLATE; shape and colour: INSERT; button and click: the cursor modes; release:
    ASSEMBLE), so the values of unread fields never matter. `cursor_dropout` is the summed-probability
    loss's probability dropout (training only); the other cursor losses have none.

    `balance` "row" (the paper's): per row, the sum of its active heads' losses, averaged over all
    rows, so a head read on a tenth of the rows (colour, on RC-2) weighs a tenth of the mode.
    "head": the sum over heads of each head's mean over the rows that read it, so every head read in
    the batch weighs the same as the mode. `weights` multiplies a head's term in either (a head not
    named: 1, the paper's): the mode's, to give back to the mode what "head" gives the heads read on
    few rows; the release's, read on a tenth of RC-2's rows.

    Raises:
        ValueError: cursor dropout with a cursor loss other than the summed probability, an unknown
            balance, or a weight for no head.
    """
    if cursor_dropout and cursor != CursorLoss.SUMMED:
        raise ValueError(f"cursor dropout applies to the summed-probability loss, not {cursor.value}")
    if balance not in LOSS_BALANCES:
        raise ValueError(f"loss balance must be one of {LOSS_BALANCES}, got {balance!r}")
    if weights and not set(weights) <= set(HEADS):
        raise ValueError(f"loss weights name heads {sorted(set(weights) - set(HEADS))}; heads: {HEADS}")
    active = active_heads(batch.expert.mode)
    rows = len(batch)
    per_row: dict[str, torch.Tensor] = {}
    hits: dict[str, torch.Tensor] = {}
    # Every loss in float32: under bfloat16 autocast the heads' logits may come in as bfloat16 (the
    # pixel logits are float32 already, InstructioNet._pixel_logits); .float() is free on float32.
    for name in ("mode", *PARAMETERS):
        label = getattr(batch.expert, name)
        discrete = logits.discrete[name].float()
        per_row[name] = F.cross_entropy(discrete, label, reduction="none")
        hits[name] = discrete.argmax(dim=1) == label
    for name, mask in (("click", batch.click_mask), ("release", batch.release_mask)):
        head_logits = getattr(logits, name).float()
        gate = active[:, HEADS.index(name)]
        # Inactive rows may carry empty masks (summed: -log 0 = inf); give them a harmless target.
        safe = torch.where(gate[:, None, None], mask, torch.ones_like(mask))
        per_row[name] = (
            summed_probability_loss(head_logits, safe, cursor_dropout)
            if cursor_dropout
            else CURSOR_LOSSES[cursor](head_logits, safe)
        )
        hits[name] = _pixel_hit(head_logits, mask)
    total = logits.click.new_zeros((), dtype=torch.float32)
    losses: dict[str, torch.Tensor] = {}
    accuracy: dict[str, float] = {}
    counts: dict[str, int] = {}
    for index, name in enumerate(HEADS):
        gate = active[:, index]
        count = int(gate.sum())
        masked = torch.where(gate, per_row[name], torch.zeros_like(per_row[name]))
        summed = masked.sum()
        losses[name] = summed / max(count, 1)
        term = losses[name] if balance == "head" else summed / rows
        total = total + (weights.get(name, 1.0) * term if weights else term)
        counts[name] = count
        if count:
            accuracy[name] = float(hits[name][gate].float().mean())
    return LossOutput(total, losses, accuracy, counts)


def compute_loss(
    model: InstructioNet,
    batch: PolicyBatch,
    cursor_dropout: float = 0.0,
    balance: str = "row",
    weights: Mapping[str, float] | None = None,
) -> LossOutput:
    """Teacher-forced forward pass and `policy_loss` with the model's configured cursor loss."""
    logits = model(batch.obs, batch.expert)
    return policy_loss(logits, batch, model.config.cursor_loss, cursor_dropout, balance, weights)
