"""LDraw colour codes used by InstructioNet: names, sRGB values and transparency.

Source: LDraw.org ``LDConfig.ldr`` (``!LDRAW_ORG Configuration UPDATE 2025-11-10``); each entry's name
is the ``!COLOUR`` name, ``rgb`` its ``VALUE`` and ``alpha`` its ``ALPHA`` (255 where the line has none).
Every code the LTRON generators use is defined there, including 128 (``Dark_Nougat``) and 297
(``Pearl_Gold``, a pearlescent colour that we render as its flat ``VALUE``). Older LDConfig releases
differ in some values (for example ``Tan`` 19); the current release is the reference.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

from common.errors import UnknownColorError


@dataclass(frozen=True)
class LDrawColor:
    """One LDraw colour: code, LDConfig name, sRGB value (0-255 each) and alpha (255 = opaque)."""

    code: int
    name: str
    rgb: tuple[int, int, int]
    alpha: int = 255

    @property
    def transparent(self) -> bool:
        """True for the ``Trans_*`` colours (alpha below 255)."""
        return self.alpha < 255


def _entry(code: int, name: str, value: str, alpha: int = 255) -> tuple[int, LDrawColor]:
    # Values are kept as LDConfig's hex strings so that they can be compared with the file by eye.
    rgb = (int(value[1:3], 16), int(value[3:5], 16), int(value[5:7], 16))
    return code, LDrawColor(code, name, rgb, alpha)


COLORS: Mapping[int, LDrawColor] = MappingProxyType(
    dict(
        [
            _entry(0, "Black", "#1B2A34"),
            _entry(1, "Blue", "#1E5AA8"),
            _entry(2, "Green", "#00852B"),
            _entry(3, "Dark_Turquoise", "#069D9F"),
            _entry(4, "Red", "#B40000"),
            _entry(5, "Dark_Pink", "#D3359D"),
            _entry(6, "Brown", "#543324"),
            _entry(7, "Light_Grey", "#8A928D"),
            _entry(8, "Dark_Grey", "#545955"),
            _entry(9, "Light_Blue", "#97CBD9"),
            _entry(10, "Bright_Green", "#58AB41"),
            _entry(11, "Light_Turquoise", "#00AAA4"),
            _entry(12, "Salmon", "#F06D61"),
            _entry(13, "Pink", "#F6A9BB"),
            _entry(14, "Yellow", "#FAC80A"),
            _entry(15, "White", "#F4F4F4"),
            _entry(19, "Tan", "#D7BA8C"),
            _entry(22, "Purple", "#671F81"),
            _entry(25, "Orange", "#D67923"),
            _entry(26, "Magenta", "#901F76"),
            _entry(27, "Lime", "#A5CA18"),
            _entry(28, "Dark_Tan", "#897D62"),
            _entry(29, "Bright_Pink", "#FF9ECD"),
            _entry(31, "Lavender", "#CDA4DE"),
            _entry(70, "Reddish_Brown", "#5F3109"),
            _entry(71, "Light_Bluish_Grey", "#969696"),
            _entry(72, "Dark_Bluish_Grey", "#646464"),
            _entry(73, "Medium_Blue", "#7396C8"),
            _entry(84, "Medium_Nougat", "#AA7D55"),
            _entry(85, "Medium_Lilac", "#441A91"),
            _entry(128, "Dark_Nougat", "#AD6140"),
            _entry(272, "Dark_Blue", "#19325A"),
            _entry(288, "Dark_Green", "#00451A"),
            _entry(297, "Pearl_Gold", "#AA7F2E"),
            _entry(308, "Dark_Brown", "#352100"),
            _entry(320, "Dark_Red", "#720012"),
            _entry(33, "Trans_Dark_Blue", "#0020A0", 128),
            _entry(35, "Trans_Bright_Green", "#56E646", 128),
            _entry(36, "Trans_Red", "#C91A09", 128),
            _entry(38, "Trans_Neon_Orange", "#FF800D", 128),
            _entry(43, "Trans_Light_Blue", "#AEE9EF", 128),
            _entry(46, "Trans_Yellow", "#F5CD2F", 128),
            _entry(47, "Trans_Clear", "#FCFCFC", 128),
        ]
    )
)
"""Every colour the simulator knows, keyed by LDraw code."""

RC_COLORS: tuple[int, ...] = (1, 4, 7, 14, 22, 25)
"""RC-k palette (LTRON ``rco``/``rca``): blue, red, light grey, yellow, purple, orange."""

RCV_BODY_COLORS: tuple[int, ...] = (
    0,
    1,
    4,
    5,
    7,
    8,
    9,
    10,
    11,
    12,
    14,
    15,
    22,
    25,
    29,
    31,
    70,
    128,
    288,
    308,
    320,
)
"""The 21 opaque codes RC-Vehicles draws its 1-5 colour body palette from."""
RCV_WHEEL_COLORS: tuple[int, ...] = (0, 7, 15)
RCV_TIRE_COLORS: tuple[int, ...] = (0,)
RCV_LIGHT_COLORS: tuple[int, ...] = (33, 35, 36, 38, 46)
RCV_WINDSHIELD_COLORS: tuple[int, ...] = (43, 47)


def color(code: int) -> LDrawColor:
    """Look up an LDraw colour code.

    Args:
        code: LDraw colour code, e.g. 4 for red.

    Returns:
        The colour's name, sRGB value and alpha.

    Raises:
        UnknownColorError: the code is not in ``COLORS``.
    """
    try:
        return COLORS[code]
    except KeyError:
        raise UnknownColorError(
            f"unknown LDraw colour code {code!r}; valid codes are the keys of "
            f"common.bricks.colors.COLORS: {sorted(COLORS)}"
        ) from None
