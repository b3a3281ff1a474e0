"""PolicyConfig: the InstructioNet network's sizes, head sizes and loss choice, with named presets."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from enum import StrEnum
from typing import Any

from common.errors import PolicyError
from common.wire.labels import SHAPES  # the shape head's size, on the wire's floor; re-exported

PATCH = 16
"""Patch size in pixels (paper: 16x16); the DPT's resampling steps are built for it."""

RC_COLORS = 6
"""Palette size of the RC datasets (common.data.registry): the default colour head."""


PARAMETERS = ("rotation", "translation", "shape", "color", "button")
"""The discrete mode parameters, in the order the heads decode them (after mode, before the cursor)."""

HEADS = ("mode", *PARAMETERS, "click", "release")
"""Every head, in decoding order."""

LOSS_BALANCES = ("row", "head")
"""How the imitation loss weighs its heads (`common.policy.losses.policy_loss`): "row" is the paper's."""


class CursorLoss(StrEnum):
    """Cursor (click and release) loss over the expert's mask of equally correct pixels (paper 3.5)."""

    SUMMED = "summed"
    """-log of the total probability on the mask (the paper's default and best)."""
    BCE = "bce"
    """Binary cross-entropy of each pixel's logit against the mask."""
    MSE = "mse"
    """Mean squared error of the logits to +c on the mask and -c elsewhere (c = 8.3 at 128x128)."""


@dataclass(frozen=True)
class PolicyConfig:
    """Sizes of the InstructioNet network; validated at construction.

    Attributes:
        blocks: ViT blocks.
        width: ViT channels.
        heads: attention heads (divides width).
        mlp_ratio: ViT feed-forward width as a multiple of `width`.
        dropout: dropout in the ViT blocks and on the token embedding (ltron-torch: 0.1).
        image_size: observation height and width (a multiple of 32: the DPT halves the 16x16 token grid).
        dpt_channels: reassemble and fusion channels of each DPT decoder (ltron-torch: 256).
        dense_channels: channels of the dense per-pixel features the cursor attends over (ltron-torch: 64).
        num_shapes: shape head size, class ids including 0 (the env's `shape` space).
        num_colors: colour head size, the palette size (the env's `color` space).
        recolor: add the two selective-modification tokens (observation key `recolor`).
        conditional: condition each head on the values chosen by the earlier ones (False: the paper's
            cut-connections ablation).
        cursor_loss: which cursor loss `common.policy.losses` computes.
        patch_norm: normalise each 16x16 patch over its pixels and channels before embedding it
            (ltron-torch). That maps every flat patch of one hue to the same vector, whatever its
            brightness, and every grey one to zero: False embeds the centred patch as it is.
        release_scale: the release decoder's DPT and dense channels, as a multiple of `dpt_channels`
            and `dense_channels` (1: two decoders of one size, as in ltron-torch). Its target is one
            stud or tube, 4-8 pixels at 128x128, and the release decoder runs only on ASSEMBLE rows
            (about a tenth on RC-2), so widening it costs little (docs/train.md, "The release").
    """

    blocks: int = 4
    width: int = 128
    heads: int = 4
    mlp_ratio: int = 4
    dropout: float = 0.0
    image_size: int = 128
    dpt_channels: int = 16
    dense_channels: int = 16
    num_shapes: int = SHAPES
    num_colors: int = RC_COLORS
    recolor: bool = False
    conditional: bool = True
    cursor_loss: CursorLoss = CursorLoss.SUMMED
    patch_norm: bool = True
    release_scale: int = 1

    def __post_init__(self) -> None:
        positive = (
            "blocks",
            "width",
            "heads",
            "mlp_ratio",
            "dpt_channels",
            "dense_channels",
            "release_scale",
        )
        for name in positive:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PolicyError(f"{name} must be a positive integer, got {value!r}")
        if self.width % self.heads:
            raise PolicyError(f"width ({self.width}) must be a multiple of heads ({self.heads})")
        if self.dpt_channels < 2:
            raise PolicyError(
                f"dpt_channels must be >= 2 (the dense head halves it), got {self.dpt_channels}"
            )
        if not 0.0 <= self.dropout < 1.0:
            raise PolicyError(f"dropout must be in [0, 1), got {self.dropout}")
        if self.image_size < 32 or self.image_size % (2 * PATCH):
            raise PolicyError(f"image_size must be a positive multiple of {2 * PATCH}, got {self.image_size}")
        if self.num_shapes < 2:
            raise PolicyError(f"num_shapes must be >= 2 (class 0 is none), got {self.num_shapes}")
        if self.num_colors < 1:
            raise PolicyError(f"num_colors must be >= 1, got {self.num_colors}")
        try:
            object.__setattr__(self, "cursor_loss", CursorLoss(self.cursor_loss))
        except ValueError:
            valid = ", ".join(c.value for c in CursorLoss)
            raise PolicyError(f"cursor_loss must be one of {valid}, got {self.cursor_loss!r}") from None

    @property
    def grid(self) -> int:
        """Patches per image side (8 at 128x128)."""
        return self.image_size // PATCH

    @property
    def tokens(self) -> int:
        """Transformer tokens: both images' patches, decoder and phase tokens, and the recolor pair."""
        return 2 * self.grid**2 + 2 + (2 if self.recolor else 0)

    @property
    def taps(self) -> tuple[int, ...]:
        """0-based blocks whose current-image tokens feed the DPTs: blocks 3, 6, 9, 12 of 12, scaled."""
        return tuple(math.ceil(k * self.blocks / 4) - 1 for k in range(1, 5))

    def as_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (for checkpoints and `instructionet policy info`)."""
        return {
            f.name: (str(v) if isinstance(v := getattr(self, f.name), StrEnum) else v) for f in fields(self)
        }


PRESETS: dict[str, PolicyConfig] = {
    # The paper's model (12 x 512 x 8) with ltron-torch's DPT widths: a GPU preset.
    "paper": PolicyConfig(blocks=12, width=512, heads=8, dropout=0.1, dpt_channels=256, dense_channels=64),
    # CPU presets: on a CPU the full-resolution dense decoder dominates (reference/stack-notes.md
    # section 8), so they keep it narrow.
    "small": PolicyConfig(blocks=6, width=256, heads=8, dpt_channels=32, dense_channels=16),
    "tiny": PolicyConfig(blocks=4, width=128, heads=4, dpt_channels=16, dense_channels=16),
}


def preset(name: str, **overrides: Any) -> PolicyConfig:
    """The named preset, with any fields replaced (e.g. ``preset("tiny", num_colors=28)``).

    Raises:
        PolicyError: an unknown preset name or field, or an invalid value.
    """
    if name not in PRESETS:
        raise PolicyError(f"unknown policy preset {name!r}; presets: {', '.join(PRESETS)}")
    unknown = sorted(set(overrides) - {f.name for f in fields(PolicyConfig)})
    if unknown:
        raise PolicyError(f"unknown policy config field(s) {unknown}")
    return replace(PRESETS[name], **overrides)
