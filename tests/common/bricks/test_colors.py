from __future__ import annotations

import pytest

from common.bricks.colors import (
    COLORS,
    RC_COLORS,
    RCV_BODY_COLORS,
    RCV_LIGHT_COLORS,
    RCV_TIRE_COLORS,
    RCV_WHEEL_COLORS,
    RCV_WINDSHIELD_COLORS,
    LDrawColor,
    color,
)
from common.errors import InstructioNetError, UnknownColorError

OPAQUE = (0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 19, 22, 25, 26, 27, 28, 29, 31)
OPAQUE += (70, 71, 72, 73, 84, 85, 128, 272, 288, 297, 308, 320)
TRANSPARENT = (33, 35, 36, 38, 43, 46, 47)


@pytest.mark.parametrize("code", OPAQUE)
def test_opaque_colours_present(code: int) -> None:
    c = color(code)
    assert c.code == code
    assert c.alpha == 255
    assert not c.transparent
    assert not c.name.startswith("Trans_")


@pytest.mark.parametrize("code", TRANSPARENT)
def test_transparent_colours_present(code: int) -> None:
    c = color(code)
    assert c.alpha < 255
    assert c.transparent
    assert c.name.startswith("Trans_")


def test_all_entries_are_well_formed() -> None:
    for code, c in COLORS.items():
        assert isinstance(c, LDrawColor)
        assert c.code == code
        assert len(c.rgb) == 3
        assert all(isinstance(v, int) and 0 <= v <= 255 for v in c.rgb)
        assert 0 < c.alpha <= 255
        assert c.name and " " not in c.name


def test_known_values_match_ldconfig() -> None:
    assert color(0) == LDrawColor(0, "Black", (0x1B, 0x2A, 0x34), 255)
    assert color(4).rgb == (0xB4, 0x00, 0x00)
    assert color(47) == LDrawColor(47, "Trans_Clear", (0xFC, 0xFC, 0xFC), 128)
    assert color(128).name == "Dark_Nougat"


def test_palettes_only_use_known_colours() -> None:
    palettes = (RC_COLORS, RCV_BODY_COLORS, RCV_WHEEL_COLORS, RCV_TIRE_COLORS)
    palettes += (RCV_LIGHT_COLORS, RCV_WINDSHIELD_COLORS)
    for palette in palettes:
        assert len(set(palette)) == len(palette)
        for code in palette:
            color(code)
    assert len(RCV_BODY_COLORS) == 21
    assert not any(color(c).transparent for c in RCV_BODY_COLORS + RCV_WHEEL_COLORS + RCV_TIRE_COLORS)
    assert all(color(c).transparent for c in RCV_LIGHT_COLORS + RCV_WINDSHIELD_COLORS)


def test_rc_colour_names() -> None:
    names = [color(c).name for c in RC_COLORS]
    assert names == ["Blue", "Red", "Light_Grey", "Yellow", "Purple", "Orange"]


@pytest.mark.parametrize("code", [16, 24, 9999, -1])
def test_unknown_code_raises(code: int) -> None:
    with pytest.raises(UnknownColorError) as info:
        color(code)
    message = str(info.value)
    assert f"colour code {code};" in message
    assert "COLORS" in message
    assert isinstance(info.value, InstructioNetError)
    assert isinstance(info.value, KeyError)
