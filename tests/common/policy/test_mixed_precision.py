"""bfloat16 autocast (the GPU learner's, here on the CPU): the pixel logits and every loss stay float32."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from common.env.spaces import Mode
from common.policy.batch import PolicyBatch
from common.policy.config import CursorLoss, preset
from common.policy.losses import compute_loss
from common.policy.network import Choices, InstructioNet
from common.policy.obs import ObsTensors

MODES = [Mode.ASSEMBLE, Mode.DISASSEMBLE, Mode.INSERT, Mode.ROTATE]
"""Both decoders (ASSEMBLE), the click decoder alone, neither, and a cursor mode with a rotation."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def batch(size: int = 128) -> PolicyBatch:
    generator = torch.Generator().manual_seed(0)
    rows = len(MODES)
    obs = ObsTensors(
        torch.rand(rows, 3, size, size, generator=generator),
        torch.rand(rows, 3, size, size, generator=generator),
        torch.zeros(rows, dtype=torch.int64),
        None,
    )
    expert = Choices(
        mode=torch.tensor([int(m) for m in MODES]),
        rotation=torch.full((rows,), 5),
        translation=torch.full((rows,), 7),
        shape=torch.full((rows,), 3),
        color=torch.full((rows,), 1),
        button=torch.ones(rows, dtype=torch.int64),
        click=torch.tensor([[10, 20]] * rows),
        release=torch.tensor([[30, 40]] * rows),
    )
    masks = [torch.zeros(rows, size, size, dtype=torch.bool) for _ in range(2)]
    masks[0][:, 10:12, 20:23] = True
    masks[1][:, 30, 40] = True
    return PolicyBatch(obs, expert, *masks)


def test_pixel_logits_and_losses_are_float32_under_bfloat16_autocast() -> None:
    torch.manual_seed(0)
    model = InstructioNet(preset("tiny")).train()
    data = batch()
    reference = compute_loss(model, data)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        logits = model(data.obs, data.expert)
        plain = compute_loss(model, data)
        out = compute_loss(model, data, cursor_dropout=0.5)
    assert logits.discrete["mode"].dtype == torch.bfloat16  # autocast is really on for the heads
    assert logits.click.dtype == torch.float32 and logits.release.dtype == torch.float32
    assert out.total.dtype == torch.float32
    assert all(loss.dtype == torch.float32 for loss in out.losses.values())
    # A bfloat16 forward with float32 cursor losses stays close to the float32 step (at initialisation
    # each cursor loss is about the log of the pixel count over the mask's, 9.7 at 128x128).
    for head in ("click", "release"):
        assert abs(plain.losses[head].item() - reference.losses[head].item()) < 0.05
    out.total.backward()
    assert all(p.grad is None or bool(torch.isfinite(p.grad).all()) for p in model.parameters())


@pytest.mark.parametrize("cursor", [CursorLoss.BCE, CursorLoss.MSE])
def test_the_other_cursor_losses_are_float32_too(cursor: CursorLoss) -> None:
    torch.manual_seed(0)
    model = InstructioNet(replace(preset("tiny"), cursor_loss=cursor))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = compute_loss(model, batch())
    assert out.total.dtype == torch.float32 and out.losses["click"].dtype == torch.float32


def test_choose_runs_under_autocast() -> None:
    torch.manual_seed(0)
    model = InstructioNet(preset("tiny")).eval()
    with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
        chosen = model.choose(batch().obs, sample=False)
    assert chosen.click.shape == (len(MODES), 2) and chosen.click.dtype == torch.int64
