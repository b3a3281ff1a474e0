"""InstructioNet: output shapes per preset, head conditioning and the cut-connections ablation."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from common.env.spaces import Mode
from common.errors import PolicyError
from common.policy.batch import collate
from common.policy.config import PRESETS, PolicyConfig, preset
from common.policy.losses import policy_loss
from common.policy.network import (
    HEADS,
    PARAMETERS,
    Choices,
    HeadLogits,
    InstructioNet,
    active_heads,
    parameter_count,
)
from common.policy.obs import ObsTensors
from common.wire.messages import TransitionBatch


def random_obs(config: PolicyConfig, batch: int) -> ObsTensors:
    size = config.image_size
    recolor = torch.randint(0, config.num_colors, (batch, 2)) if config.recolor else None
    return ObsTensors(
        torch.rand(batch, 3, size, size),
        torch.rand(batch, 3, size, size),
        torch.randint(0, 2, (batch,)),
        recolor,
    )


def teacher(mode: list[int], size: int = 128) -> Choices:
    batch = len(mode)
    return Choices(
        mode=torch.tensor(mode),
        rotation=torch.full((batch,), 5),
        translation=torch.full((batch,), 7),
        shape=torch.full((batch,), 3),
        color=torch.full((batch,), 1),
        button=torch.ones(batch, dtype=torch.int64),
        click=torch.tensor([[10, 20]] * batch),
        release=torch.tensor([[30, 40]] * batch),
    )


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_head_has_its_action_space_size(name: str) -> None:
    torch.manual_seed(0)
    config = preset(name)
    model = InstructioNet(config).eval()
    with torch.inference_mode():
        out = model(random_obs(config, 1), teacher([Mode.ASSEMBLE]))
    sizes = {name: logits.shape for name, logits in out.discrete.items()}
    assert sizes == {
        "mode": (1, 9),
        "rotation": (1, 24),
        "translation": (1, 30),
        "shape": (1, 69),
        "color": (1, 6),
        "button": (1, 2),
    }
    assert out.click.shape == out.release.shape == (1, 128, 128)


def test_parameter_counts_grow_with_the_presets() -> None:
    counts = {name: parameter_count(InstructioNet(preset(name))) for name in ("tiny", "small", "paper")}
    assert counts["tiny"] < 1.5e6 < counts["small"] < 10e6 < 40e6 < counts["paper"] < 70e6


def test_the_colour_and_recolor_sizes_follow_the_config() -> None:
    config = preset("tiny", num_colors=28, recolor=True)
    model = InstructioNet(config)
    out = model(random_obs(config, 2), teacher([Mode.INSERT, Mode.PUSH]))
    assert out.discrete["color"].shape == (2, 28)


def test_recolor_must_match_the_config() -> None:
    with_pair = preset("tiny", recolor=True)
    with pytest.raises(PolicyError, match="recolor"):
        InstructioNet(preset("tiny"))(random_obs(with_pair, 1), teacher([Mode.PUSH]))
    with pytest.raises(PolicyError, match="recolor"):
        InstructioNet(with_pair)(random_obs(preset("tiny"), 1), teacher([Mode.PUSH]))


def test_images_of_another_size_are_refused() -> None:
    obs = random_obs(preset("tiny", image_size=64), 1)
    with pytest.raises(PolicyError, match=r"\(B, 3, 128, 128\)"):
        InstructioNet(preset("tiny"))(obs, teacher([Mode.PUSH]))


def test_patches_are_unfolds_vectors_in_row_major_order() -> None:
    model = InstructioNet(preset("tiny"))
    images = torch.rand(3, 3, 128, 128)
    unfolded = torch.nn.functional.unfold(images * 2.0 - 1.0, kernel_size=16, stride=16).transpose(1, 2)
    assert torch.equal(model._patches(images), unfolded)
    # One bright pixel of channel 1 at (row 37, col 90): patch (2, 5) of the 8 x 8 grid, entry
    # 256 * 1 + 16 * (37 % 16) + 90 % 16 of its vector.
    image = torch.zeros(1, 3, 128, 128)
    image[0, 1, 37, 90] = 1.0
    hot = (model._patches(image)[0] > 0).nonzero().tolist()
    assert hot == [[2 * 8 + 5, 256 + 16 * 5 + 10]]


def test_a_smaller_image_size_gives_dense_maps_of_that_size() -> None:
    config = preset("tiny", image_size=64)
    out = InstructioNet(config)(random_obs(config, 1), teacher([Mode.ASSEMBLE], 64))
    assert config.tokens == 34
    assert out.click.shape == (1, 64, 64)


def test_release_scale_widens_the_release_decoder_alone() -> None:
    base, wide = InstructioNet(preset("tiny")), InstructioNet(preset("tiny", release_scale=4))
    assert wide.release_decoder.head2.out_channels == 4 * base.release_decoder.head2.out_channels
    assert wide.release_decoder.fusion[0].project.out_channels == 64
    assert wide.release_query[-1].out_features == 64
    click = sum(p.numel() for p in base.click_decoder.parameters())
    assert sum(p.numel() for p in wide.click_decoder.parameters()) == click
    out = wide(random_obs(wide.config, 2), teacher([Mode.ASSEMBLE, Mode.INSERT]))
    assert out.release.shape == (2, 128, 128)
    assert out.release[1].abs().sum() == 0  # an INSERT row reads no release: its decoder did not run
    assert out.release[0].abs().sum() > 0


def outputs(model: InstructioNet, obs: ObsTensors, choices: Choices) -> dict[str, torch.Tensor]:
    with torch.no_grad():
        out = model(obs, choices)
    return {**out.discrete, "click": out.click, "release": out.release}


EARLIER = {
    "mode": replace(teacher([Mode.ASSEMBLE]), mode=torch.tensor([Mode.DISASSEMBLE])),
    "button": replace(teacher([Mode.ASSEMBLE]), button=torch.zeros(1, dtype=torch.int64)),
    "click": replace(teacher([Mode.ASSEMBLE]), click=torch.tensor([[100, 3]])),
}


@pytest.mark.parametrize("changed", sorted(EARLIER))
def test_later_heads_depend_on_earlier_choices(changed: str) -> None:
    torch.manual_seed(0)
    config = preset("tiny")
    model = InstructioNet(config).eval()
    obs = random_obs(config, 1)
    before = outputs(model, obs, teacher([Mode.ASSEMBLE]))
    after = outputs(model, obs, EARLIER[changed])
    assert not torch.equal(before["release"], after["release"])
    assert torch.equal(before["mode"], after["mode"])  # the first head reads no choice


@pytest.mark.parametrize("changed", sorted(EARLIER))
def test_the_cut_flag_removes_every_link(changed: str) -> None:
    torch.manual_seed(0)
    config = preset("tiny", conditional=False)
    model = InstructioNet(config).eval()
    obs = random_obs(config, 1)
    before = outputs(model, obs, teacher([Mode.ASSEMBLE]))
    after = outputs(model, obs, EARLIER[changed])
    # DISASSEMBLE reads no release, so its release logits are not computed (zeros): compare the rest.
    heads = [head for head in before if changed != "mode" or head != "release"]
    assert all(torch.equal(before[head], after[head]) for head in heads)


def test_without_links_no_gradient_reaches_the_choice_embeddings() -> None:
    config = preset("tiny", conditional=False)
    model = InstructioNet(config)
    out = model(random_obs(config, 2), teacher([Mode.ASSEMBLE, Mode.ROTATE]))
    loss = sum(logits.sum() for logits in out.discrete.values()) + out.click.sum() + out.release.sum()
    loss.backward()
    unused = [model.choice_embed, model.click_embed]
    assert all(p.grad is None for module in unused for p in module.parameters())
    assert all(p.grad is not None for p in model.click_query.parameters())


def test_choose_never_picks_rotation_zero_or_shape_zero() -> None:
    torch.manual_seed(0)
    config = preset("tiny")
    model = InstructioNet(config).eval()
    with torch.no_grad():
        model.heads["rotation"][-1].bias[0] = 1e4
        model.heads["shape"][-1].bias[0] = 1e4
    for sample in (False, True):
        with torch.inference_mode():
            choices = model.choose(
                random_obs(config, 8), sample=sample, generator=torch.Generator().manual_seed(0)
            )
        assert (choices.rotation > 0).all() and (choices.shape > 0).all()


def test_sampling_follows_the_generator() -> None:
    torch.manual_seed(0)
    config = preset("tiny")
    model = InstructioNet(config).eval()
    obs = random_obs(config, 16)

    def draw(seed: int) -> Choices:
        with torch.inference_mode():
            return model.choose(obs, sample=True, generator=torch.Generator().manual_seed(seed))

    first, again, other = draw(1), draw(1), draw(2)
    assert all(torch.equal(getattr(first, k), getattr(again, k)) for k in vars(first))
    assert not all(torch.equal(getattr(first, k), getattr(other, k)) for k in vars(first))


def _every_row(model: InstructioNet, obs: ObsTensors, teacher: Choices) -> HeadLogits:
    """The teacher-forced logits with both dense decoders run on every row (what `forward` avoids)."""
    feature, taps = model.encode(obs)
    gates = active_heads(teacher.mode)
    discrete = {"mode": model.heads["mode"](feature)}
    feature = model._condition(feature, "mode", teacher.mode, gates[:, 0].float())
    for index, name in enumerate(PARAMETERS, start=1):
        discrete[name] = model.heads[name](feature)
        feature = model._condition(feature, name, getattr(teacher, name), gates[:, index].float())
    dense = model.click_decoder(taps)
    click = model._pixel_logits(model.click_query(feature), dense)
    if model.config.conditional:
        gate = gates[:, HEADS.index("click"), None].float()
        feature = feature + gate * model.click_embed(model._click_feature(dense, teacher.click))
    release = model._pixel_logits(model.release_query(feature), model.release_decoder(taps))
    return HeadLogits(discrete, click, release)


@pytest.mark.parametrize(("conditional", "release_scale"), [(True, 1), (False, 1), (True, 2)])
def test_decoders_on_the_rows_that_read_them_give_the_full_gradients(
    wire: TransitionBatch, conditional: bool, release_scale: int
) -> None:
    torch.manual_seed(0)
    config = preset("tiny", conditional=conditional, release_scale=release_scale)
    model = InstructioNet(config).double()  # float64, so that summation order cannot hide a difference
    batch = collate(wire.transitions, wire.instructions, config)
    obs = replace(batch.obs, image=batch.obs.image.double(), target_image=batch.obs.target_image.double())
    batch = replace(batch, obs=obs)
    modes = set(batch.expert.mode.tolist())
    assert Mode.ASSEMBLE in modes and Mode.INSERT in modes  # rows with and without each cursor
    grads = []
    for logits in (model(batch.obs, batch.expert), _every_row(model, batch.obs, batch.expert)):
        model.zero_grad()
        loss = policy_loss(logits, batch, config.cursor_loss)
        loss.total.backward()
        grads.append(
            (
                loss.total.detach(),
                {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None},
            )
        )
    (rows_loss, rows_grads), (full_loss, full_grads) = grads
    torch.testing.assert_close(rows_loss, full_loss, rtol=0, atol=1e-12)
    assert rows_grads.keys() == full_grads.keys()
    for name, grad in full_grads.items():  # measured: at most 6e-14 apart
        torch.testing.assert_close(rows_grads[name], grad, rtol=0, atol=1e-10, msg=name)
