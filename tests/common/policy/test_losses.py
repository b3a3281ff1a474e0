"""Losses: each cursor loss against a hand computation, head masking by the expert's mode, accuracies."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
import torch

from common.env.spaces import Mode
from common.policy.batch import PolicyBatch, collate
from common.policy.config import CursorLoss, preset
from common.policy.losses import (
    binary_cross_entropy_loss,
    compute_loss,
    constant_regression_loss,
    mse_constant,
    policy_loss,
    summed_probability_loss,
)
from common.policy.network import Choices, HeadLogits, InstructioNet
from common.policy.obs import ObsTensors
from common.wire.messages import TransitionBatch

LOGITS = torch.tensor([[[0.0, 1.0], [2.0, -1.0]]])  # one row, a 2x2 "image"
MASK = torch.tensor([[[False, True], [True, False]]])


def test_summed_probability_is_minus_log_of_the_mass_on_the_mask() -> None:
    e = [math.exp(v) for v in (0.0, 1.0, 2.0, -1.0)]
    expected = -math.log((e[1] + e[2]) / sum(e))
    assert summed_probability_loss(LOGITS, MASK).item() == pytest.approx(expected, rel=1e-5)


def test_binary_cross_entropy_is_the_pixel_mean() -> None:
    def sigmoid(x: float) -> float:
        return 1 / (1 + math.exp(-x))

    terms = [
        -math.log(1 - sigmoid(0.0)),
        -math.log(sigmoid(1.0)),
        -math.log(sigmoid(2.0)),
        -math.log(1 - sigmoid(-1.0)),
    ]
    assert binary_cross_entropy_loss(LOGITS, MASK).item() == pytest.approx(sum(terms) / 4, rel=1e-5)


def test_constant_regression_pushes_to_plus_and_minus_c() -> None:
    c = mse_constant(4)
    expected = ((0.0 + c) ** 2 + (1.0 - c) ** 2 + (2.0 - c) ** 2 + (-1.0 + c) ** 2) / 4
    assert constant_regression_loss(LOGITS, MASK).item() == pytest.approx(expected, rel=1e-5)


def test_the_mse_constant_is_8_3_at_128x128_and_gives_0_999() -> None:
    c = mse_constant(128 * 128)
    assert c == pytest.approx(8.3, abs=0.01)
    assert math.exp(c) / (math.exp(c) + (128 * 128 - 1) * math.exp(-c)) == pytest.approx(0.999)


def tiny_batch(modes: list[Mode]) -> tuple[HeadLogits, PolicyBatch]:
    """Hand-made logits and labels on 2x2 images."""
    rows = len(modes)
    torch.manual_seed(0)
    sizes = {"mode": 9, "rotation": 24, "translation": 30, "shape": 5, "color": 3, "button": 2}
    logits = HeadLogits(
        {name: torch.randn(rows, n) for name, n in sizes.items()},
        torch.randn(rows, 2, 2),
        torch.randn(rows, 2, 2),
    )
    zeros = torch.zeros(rows, dtype=torch.int64)
    expert = Choices(
        mode=torch.tensor([int(m) for m in modes]),
        rotation=zeros + 3,
        translation=zeros + 4,
        shape=zeros + 2,
        color=zeros + 1,
        button=zeros + 1,
        click=torch.zeros(rows, 2, dtype=torch.int64),
        release=torch.zeros(rows, 2, dtype=torch.int64),
    )
    obs = ObsTensors(torch.zeros(rows, 3, 2, 2), torch.zeros(rows, 3, 2, 2), zeros)
    return logits, PolicyBatch(obs, expert, MASK.repeat(rows, 1, 1), MASK.repeat(rows, 1, 1))


def ce(logits: torch.Tensor, label: int) -> float:
    return float(logits.logsumexp(0) - logits[label])


def test_total_sums_the_active_heads_per_row_and_averages_rows() -> None:
    logits, batch = tiny_batch([Mode.ROTATE, Mode.INSERT, Mode.PUSH])
    out = policy_loss(logits, batch)
    d = logits.discrete
    rotate_row = ce(d["mode"][0], 0) + ce(d["rotation"][0], 3) + ce(d["button"][0], 1)
    rotate_row += float(summed_probability_loss(logits.click[:1], MASK))
    insert_row = ce(d["mode"][1], 2) + ce(d["shape"][1], 2) + ce(d["color"][1], 1)
    push_row = ce(d["mode"][2], 5)
    assert out.total.item() == pytest.approx((rotate_row + insert_row + push_row) / 3, rel=1e-5)
    assert out.counts == {
        "mode": 3,
        "rotation": 1,
        "translation": 0,
        "shape": 1,
        "color": 1,
        "button": 1,
        "click": 1,
        "release": 0,
    }
    assert out.losses["translation"].item() == 0.0
    assert "translation" not in out.accuracy and "release" not in out.accuracy
    assert out.losses["mode"].item() == pytest.approx(
        (ce(d["mode"][0], 0) + ce(d["mode"][1], 2) + push_row) / 3
    )


def test_head_balance_sums_each_heads_mean_over_the_rows_that_read_it() -> None:
    logits, batch = tiny_batch([Mode.ROTATE, Mode.INSERT, Mode.INSERT, Mode.PUSH])
    rows = policy_loss(logits, batch)
    heads = policy_loss(logits, batch, balance="head")
    assert heads.losses.keys() == rows.losses.keys()
    for name, value in rows.losses.items():  # the per-head means are the same; only the sum differs
        assert heads.losses[name].item() == pytest.approx(value.item())
    assert heads.total.item() == pytest.approx(sum(v.item() for v in rows.losses.values()), rel=1e-6)
    d = logits.discrete
    colour = (ce(d["color"][1], 1) + ce(d["color"][2], 1)) / 2  # read on 2 of 4 rows, weighs as 1
    assert heads.losses["color"].item() == pytest.approx(colour, rel=1e-6)


@pytest.mark.parametrize("balance", ["row", "head"])
def test_the_mode_weight_multiplies_the_mode_term_alone(balance: str) -> None:
    logits, batch = tiny_batch([Mode.ROTATE, Mode.INSERT, Mode.PUSH])
    plain = policy_loss(logits, batch, balance=balance)
    weighted = policy_loss(logits, batch, balance=balance, weights={"mode": 3.0})
    mode = plain.losses["mode"].item()  # mode is read on every row: its term is its mean in both
    assert weighted.total.item() == pytest.approx(plain.total.item() + 2.0 * mode, rel=1e-6)
    assert weighted.losses["mode"].item() == pytest.approx(mode)


@pytest.mark.parametrize(("balance", "share"), [("row", 1 / 4), ("head", 1.0)])
def test_a_head_weight_multiplies_that_heads_term_alone(balance: str, share: float) -> None:
    logits, batch = tiny_batch([Mode.ASSEMBLE, Mode.INSERT, Mode.PUSH, Mode.PUSH])
    plain = policy_loss(logits, batch, balance=balance)
    weighted = policy_loss(logits, batch, balance=balance, weights={"release": 4.0, "color": 1.0})
    release = plain.losses["release"].item()  # read on 1 row of 4: "row" weighs it 1/4, "head" 1
    assert weighted.total.item() == pytest.approx(plain.total.item() + 3.0 * share * release, rel=1e-6)
    assert {k: v.item() for k, v in weighted.losses.items()} == pytest.approx(
        {k: v.item() for k, v in plain.losses.items()}
    )
    assert weighted.accuracy == plain.accuracy


def test_a_weight_for_no_head_is_refused() -> None:
    logits, batch = tiny_batch([Mode.PUSH])
    with pytest.raises(ValueError, match=r"loss weights name heads \['colour'\]"):
        policy_loss(logits, batch, weights={"colour": 2.0})


def test_an_unknown_loss_balance_is_refused() -> None:
    logits, batch = tiny_batch([Mode.PUSH])
    with pytest.raises(ValueError, match="loss balance must be one of"):
        policy_loss(logits, batch, balance="batch")


def test_accuracy_counts_argmax_hits_and_clicks_inside_the_mask() -> None:
    logits, batch = tiny_batch([Mode.ASSEMBLE, Mode.ASSEMBLE])
    click = torch.tensor([[[0.0, 5.0], [0.0, 0.0]], [[5.0, 0.0], [0.0, 0.0]]])  # inside, then outside
    mode = torch.zeros(2, 9)
    mode[0, Mode.ASSEMBLE] = 1.0
    logits = HeadLogits({**logits.discrete, "mode": mode}, click, logits.release)
    out = policy_loss(logits, batch)
    assert out.accuracy["click"] == 0.5
    assert out.accuracy["mode"] == 0.5
    metrics = out.metrics()
    assert metrics["accuracy/click"] == 0.5 and metrics["count/release"] == 2.0
    assert metrics["loss"] == pytest.approx(out.total.item())


@pytest.mark.parametrize("cursor", list(CursorLoss))
def test_an_empty_mask_on_an_inactive_row_stays_finite(cursor: CursorLoss) -> None:
    logits, batch = tiny_batch([Mode.PUSH])
    batch = replace(batch, click_mask=torch.zeros_like(batch.click_mask))
    logits = HeadLogits(logits.discrete, logits.click.requires_grad_(), logits.release)
    out = policy_loss(logits, batch, cursor)
    out.total.backward()
    assert torch.isfinite(out.total)
    assert logits.click.grad is not None and torch.isfinite(logits.click.grad).all()


def test_changing_an_inactive_label_does_not_change_the_loss(wire: TransitionBatch) -> None:
    torch.manual_seed(0)
    config = preset("tiny")
    model = InstructioNet(config)
    batch = collate(wire.transitions, wire.instructions, config)
    modes = batch.expert.mode.tolist()
    assert Mode.INSERT in modes and Mode.PUSH in modes
    reference = compute_loss(model, batch).total.item()
    not_rotate = torch.tensor([m != Mode.ROTATE for m in modes])
    not_insert = torch.tensor([m != Mode.INSERT for m in modes])
    no_click = torch.tensor([m in (Mode.INSERT, Mode.PUSH, Mode.POP, Mode.PHASE, Mode.DONE) for m in modes])
    no_release = torch.tensor([m != Mode.ASSEMBLE for m in modes])
    e = batch.expert
    changed = replace(
        batch,
        expert=replace(
            e,
            rotation=torch.where(not_rotate, 17, e.rotation),
            translation=torch.full_like(e.translation, 29),
            shape=torch.where(not_insert, 60, e.shape),
            color=torch.where(not_insert, 5, e.color),
            button=torch.where(no_click, 1 - e.button, e.button),
            click=torch.where(no_click[:, None], 77, e.click),
            release=torch.where(no_release[:, None], 99, e.release),
        ),
        click_mask=torch.where(no_click[:, None, None], True, batch.click_mask),
        release_mask=torch.where(no_release[:, None, None], ~batch.release_mask, batch.release_mask),
    )
    assert compute_loss(model, changed).total.item() == pytest.approx(reference, rel=1e-6)
    # An active label does change it.
    rotated = replace(batch, expert=replace(e, rotation=torch.where(not_rotate, e.rotation, 9)))
    assert compute_loss(model, rotated).total.item() != pytest.approx(reference, rel=1e-6)


@pytest.mark.parametrize("cursor", list(CursorLoss))
def test_every_cursor_loss_trains_end_to_end(wire: TransitionBatch, cursor: CursorLoss) -> None:
    torch.manual_seed(0)
    config = preset("tiny", cursor_loss=cursor)
    model = InstructioNet(config)
    out = compute_loss(model, collate(wire.transitions[:4], wire.instructions, config))
    out.total.backward()
    assert torch.isfinite(out.total)
    assert all(p.grad is not None for p in model.click_decoder.parameters())


def test_cursor_dropout_drops_pixels_but_never_a_whole_mask() -> None:
    torch.manual_seed(0)
    logits = torch.randn(64, 8, 8)
    mask = torch.zeros(64, 8, 8, dtype=torch.bool)
    mask[:, 2, 3] = True  # one pixel: dropped half the time, which must not make the loss infinite
    mask[:32, 5, 5] = True
    plain = summed_probability_loss(logits, mask)
    assert torch.equal(summed_probability_loss(logits, mask, 0.0), plain)
    dropped = summed_probability_loss(logits, mask, 0.5)
    assert torch.isfinite(dropped).all() and not torch.allclose(dropped, plain)
    # Dropping pixels off the mask raises the mask's share: on average the loss falls.
    assert dropped.mean() < plain.mean()


def test_cursor_dropout_is_for_the_summed_probability_loss_only(wire: TransitionBatch) -> None:
    config = preset("tiny", cursor_loss=CursorLoss.BCE)
    batch = collate(wire.transitions[:4], wire.instructions, config)
    logits = InstructioNet(config)(batch.obs, batch.expert)
    with pytest.raises(ValueError, match="summed-probability loss, not bce"):
        policy_loss(logits, batch, CursorLoss.BCE, cursor_dropout=0.5)
