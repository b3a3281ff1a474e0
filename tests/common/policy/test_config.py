"""PolicyConfig: presets, derived sizes and validation errors."""

from __future__ import annotations

import pytest

from common.errors import PolicyError
from common.policy.config import PRESETS, CursorLoss, PolicyConfig, preset


def test_the_paper_preset_is_the_papers_vit() -> None:
    config = preset("paper")
    assert (config.blocks, config.width, config.heads) == (12, 512, 8)
    assert config.tokens == 130  # 64 + 64 patches, decoder token, phase token
    assert config.taps == (2, 5, 8, 11)  # blocks 3, 6, 9 and 12
    assert (config.dpt_channels, config.dense_channels) == (256, 64)


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_taps_four_distinct_blocks_ending_with_the_last(name: str) -> None:
    config = preset(name)
    assert len(set(config.taps)) == 4
    assert config.taps[-1] == config.blocks - 1
    assert list(config.taps) == sorted(config.taps)


def test_recolor_adds_two_tokens() -> None:
    assert preset("tiny", recolor=True).tokens == preset("tiny").tokens + 2


def test_overrides_replace_fields_and_keep_the_rest() -> None:
    config = preset("tiny", num_colors=28, cursor_loss="bce")
    assert config.num_colors == 28
    assert config.cursor_loss is CursorLoss.BCE
    assert config.blocks == PRESETS["tiny"].blocks


def test_an_unknown_preset_names_the_valid_ones() -> None:
    with pytest.raises(PolicyError, match="unknown policy preset 'huge'.*paper, small, tiny"):
        preset("huge")


def test_an_unknown_override_is_refused() -> None:
    with pytest.raises(PolicyError, match="depth"):
        preset("tiny", depth=3)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"blocks": 0}, "blocks must be a positive integer"),
        ({"width": 2.5}, "width must be a positive integer"),
        ({"heads": True}, "heads must be a positive integer"),
        ({"width": 100, "heads": 8}, "multiple of heads"),
        ({"dpt_channels": 1}, "dpt_channels must be >= 2"),
        ({"dropout": 1.0}, "dropout"),
        ({"image_size": 48}, "image_size must be a positive multiple of 32"),
        ({"num_shapes": 1}, "num_shapes"),
        ({"num_colors": 0}, "num_colors"),
        ({"release_scale": 0}, "release_scale must be a positive integer"),
        ({"release_scale": 1.5}, "release_scale must be a positive integer"),
        ({"cursor_loss": "huber"}, "cursor_loss must be one of summed, bce, mse"),
    ],
)
def test_invalid_values_are_refused_with_the_field_named(fields: dict[str, object], message: str) -> None:
    with pytest.raises(PolicyError, match=message):
        PolicyConfig(**fields)  # type: ignore[arg-type]


def test_as_dict_round_trips() -> None:
    config = preset("small", recolor=True, cursor_loss="mse", release_scale=2)
    assert PolicyConfig(**config.as_dict()) == config
    assert config.as_dict()["cursor_loss"] == "mse"
