"""The InstructioNet network: a ViT over both images, conditioned action heads and two DPT cursor decoders."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
import torch.nn.functional as F
from torch import nn

from common.env.spaces import MODE_KEYS, NUM_ROTATIONS, NUM_TRANSLATIONS, Mode
from common.errors import PolicyError
from common.policy.config import HEADS, PARAMETERS, PATCH, PolicyConfig
from common.policy.obs import ObsTensors

_ACTIVE = torch.tensor([[h == "mode" or h in MODE_KEYS[m] for h in HEADS] for m in Mode], dtype=torch.bool)


def head_sizes(config: PolicyConfig) -> dict[str, int]:
    """Number of values of mode and of each of PARAMETERS (the env's action space)."""
    return {
        "mode": len(Mode),
        "rotation": NUM_ROTATIONS,
        "translation": NUM_TRANSLATIONS,
        "shape": config.num_shapes,
        "color": config.num_colors,
        "button": 2,
    }


def active_heads(mode: torch.Tensor) -> torch.Tensor:
    """(B, len(HEADS)) bool: the heads that the env reads for each row's mode (mode itself always)."""
    return _ACTIVE.to(mode.device)[mode]


@dataclass(frozen=True)
class Choices:
    """One value per head and row: the expert's (teacher forcing) or the policy's (acting).

    Attributes:
        mode, rotation, translation, shape, color, button: (B,) int64 indices.
        click, release: (B, 2) int64 (row, col) pixels.
    """

    mode: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor
    shape: torch.Tensor
    color: torch.Tensor
    button: torch.Tensor
    click: torch.Tensor
    release: torch.Tensor

    def to(self, device: torch.device | str) -> Choices:
        """The same values on `device`."""
        return Choices(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


@dataclass(frozen=True)
class HeadLogits:
    """Unnormalised scores of every head.

    Attributes:
        discrete: head name -> (B, n) logits for mode and each of PARAMETERS.
        click, release: (B, H, W) pixel logits.
    """

    discrete: dict[str, torch.Tensor]
    click: torch.Tensor
    release: torch.Tensor


def _mlp(width: int, out: int) -> nn.Sequential:
    return nn.Sequential(nn.LayerNorm(width), nn.Linear(width, width), nn.GELU(), nn.Linear(width, out))


class _ResidualConv(nn.Module):
    """DPT's residual convolution unit: x + conv(relu(conv(relu(x))))."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, 3, padding=1)
        self.conv2 = nn.Conv2d(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(F.relu(x))))


class _Fusion(nn.Module):
    """DPT fusion: add the (refined) skip, refine, upsample x2, project."""

    def __init__(self, channels: int, skip: bool) -> None:
        super().__init__()
        self.skip = _ResidualConv(channels) if skip else None
        self.refine = _ResidualConv(channels)
        self.project = nn.Conv2d(channels, channels, 1)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        if self.skip is not None and skip is not None:
            x = x + self.skip(skip)
        x = F.interpolate(self.refine(x), scale_factor=2.0, mode="bilinear", align_corners=True)
        return self.project(x)


class DenseDecoder(nn.Module):
    """DPT (Ranftl et al. 2021) over four token maps: (B, width, g, g) x 4 -> (B, dense, 16 g, 16 g).

    Reassemble resamples the taps to x4, x2, x1 and x1/2 of the token grid; fusion climbs from the
    coarsest to 8 g; the head convolves, doubles once more and projects to the dense channels.
    """

    def __init__(self, width: int, channels: int, dense: int) -> None:
        super().__init__()
        self.norms = nn.ModuleList(nn.LayerNorm(width) for _ in range(4))
        self.reassemble = nn.ModuleList(
            [
                nn.Sequential(nn.Conv2d(width, channels, 1), nn.ConvTranspose2d(channels, channels, 4, 4)),
                nn.Sequential(nn.Conv2d(width, channels, 1), nn.ConvTranspose2d(channels, channels, 2, 2)),
                nn.Conv2d(width, channels, 1),
                nn.Sequential(nn.Conv2d(width, channels, 1), nn.Conv2d(channels, channels, 3, 2, 1)),
            ]
        )
        self.fusion = nn.ModuleList(_Fusion(channels, skip=i < 3) for i in range(4))
        half = channels // 2
        self.head1 = nn.Conv2d(channels, half, 3, padding=1)
        self.head2 = nn.Conv2d(half, dense, 3, padding=1)
        # Channels-last convolutions avoid a layout reorder per call (oneDNN on CPU, cuDNN with AMP):
        # about 1.4x faster training at 32 channels on one core.
        for parameter in self.parameters():
            if parameter.ndim == 4:
                parameter.data = parameter.data.contiguous(memory_format=torch.channels_last)

    def forward(self, taps: list[torch.Tensor]) -> torch.Tensor:
        """Dense features from the current-image tokens of four blocks, each (B, g*g, width)."""
        grid = math.isqrt(taps[0].shape[1])
        maps = []
        for tokens, norm, reassemble in zip(taps, self.norms, self.reassemble, strict=True):
            spatial = norm(tokens).transpose(1, 2).unflatten(2, (grid, grid))
            spatial = spatial.contiguous(memory_format=torch.channels_last)
            maps.append(reassemble(spatial))
        x = self.fusion[3](maps[3])
        for level in (2, 1, 0):
            x = self.fusion[level](x, maps[level])
        x = F.interpolate(F.relu(self.head1(x)), scale_factor=2.0, mode="bilinear", align_corners=True)
        return self.head2(x)


class InstructioNet(nn.Module):
    """The policy network (paper section 3.3).

    Tokens: the current and the top instruction image cut into 16x16 patches (one shared embedding,
    learned positions), a decoder token, a phase token and, with `recolor`, a (from, to) colour pair.
    A pre-LN ViT encodes them. Heads on the decoder token decode mode, then rotation, translation,
    shape, colour and button; each adds an embedding of its value (gated to the modes that read it)
    to the decoder feature before the next one, unless `conditional` is off. Two DPT decoders over the
    current-image tokens of four blocks give dense features; click and release are pixel logits of
    dot-product attention between the conditioned decoder feature and those features, and release is
    conditioned on the click through the clicked pixel's feature.
    """

    def __init__(self, config: PolicyConfig) -> None:
        super().__init__()
        self.config = config
        width, grid = config.width, config.grid
        # LayerNorm -> Linear -> LayerNorm, as ltron-torch: normalising each patch makes the few pixels
        # where two scenes differ stand out against a flat background, but erases the colour of flat
        # patches (PolicyConfig.patch_norm); without it the first LayerNorm is an identity.
        self.patch_embed = nn.Sequential(
            nn.LayerNorm(3 * PATCH * PATCH) if config.patch_norm else nn.Identity(),
            nn.Linear(3 * PATCH * PATCH, width),
            nn.LayerNorm(width),
        )
        self.positions = nn.Parameter(torch.zeros(1, 2 * grid * grid, width))
        self.decoder_token = nn.Parameter(torch.zeros(1, 1, width))
        self.phase_embed = nn.Embedding(2, width)
        pair = 2 if config.recolor else 0
        self.recolor_embed = nn.ModuleList(nn.Embedding(config.num_colors, width) for _ in range(pair))
        self.embed_dropout = nn.Dropout(config.dropout)
        self.blocks = nn.ModuleList(
            nn.TransformerEncoderLayer(
                width,
                config.heads,
                config.mlp_ratio * width,
                config.dropout,
                activation="gelu",
                batch_first=True,
                norm_first=True,
            )
            for _ in range(config.blocks)
        )
        self.norm = nn.LayerNorm(width)
        sizes = head_sizes(config)
        self.heads = nn.ModuleDict({name: _mlp(width, n) for name, n in sizes.items()})
        self.choice_embed = nn.ModuleDict({name: nn.Embedding(n, width) for name, n in sizes.items()})
        self.click_query = _mlp(width, config.dense_channels)
        release = config.release_scale
        self.release_query = _mlp(width, release * config.dense_channels)
        self.click_embed = nn.Linear(config.dense_channels, width)
        self.click_decoder = DenseDecoder(width, config.dpt_channels, config.dense_channels)
        self.release_decoder = DenseDecoder(
            width, release * config.dpt_channels, release * config.dense_channels
        )
        self.apply(_init)
        for parameter in (self.positions, self.decoder_token):
            nn.init.trunc_normal_(parameter, std=0.02)

    # ------------------------------------------------------------------ encoder

    def _patches(self, images: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) in [0, 1] -> (B, g*g, 3*16*16) centred patch vectors, row-major.

        Each vector is F.unfold's (channel, then row and column inside the patch), made by a view and
        one copy: unfold's im2col took 0.27 ms a call at batch 2 against 0.09 ms, twice in every action.
        """
        batch, channels, height, width = images.shape
        rows, cols = height // PATCH, width // PATCH
        patches = images.reshape(batch, channels, rows, PATCH, cols, PATCH).permute(0, 2, 4, 1, 3, 5)
        return patches.reshape(batch, rows * cols, channels * PATCH * PATCH) * 2.0 - 1.0

    def encode(self, obs: ObsTensors) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The decoder feature (B, width) and the current-image tokens (B, g*g, width) of the taps.

        Raises:
            PolicyError: images of another size, or a recolor pair missing or unexpected.
        """
        size = self.config.image_size
        if obs.image.shape[1:] != (3, size, size) or obs.target_image.shape != obs.image.shape:
            raise PolicyError(
                f"the model takes (B, 3, {size}, {size}) images, got {tuple(obs.image.shape)} "
                f"and {tuple(obs.target_image.shape)}"
            )
        if (obs.recolor is not None) != self.config.recolor:
            raise PolicyError(
                "this model reads `recolor`; pass it"
                if self.config.recolor
                else "this model has no recolor tokens"
            )
        batch = obs.image.shape[0]
        patches = torch.cat([self._patches(obs.image), self._patches(obs.target_image)], dim=1)
        tokens = [
            self.decoder_token.expand(batch, -1, -1),
            self.phase_embed(obs.phase)[:, None],
            self.patch_embed(patches) + self.positions,
        ]
        if obs.recolor is not None:
            tokens += [embed(obs.recolor[:, i])[:, None] for i, embed in enumerate(self.recolor_embed)]
        x = self.embed_dropout(torch.cat(tokens, dim=1))
        current = slice(2, 2 + self.config.grid**2)
        taps = []
        for index, block in enumerate(self.blocks):
            x = block(x)
            if index in self.config.taps:
                taps.append(x[:, current])
        return self.norm(x[:, 0]), taps

    # ------------------------------------------------------------------ heads

    def _condition(
        self, feature: torch.Tensor, name: str, value: torch.Tensor, gate: torch.Tensor
    ) -> torch.Tensor:
        """The decoder feature plus the embedding of a chosen value, where the row's mode reads it."""
        if not self.config.conditional:
            return feature
        return feature + gate[:, None] * self.choice_embed[name](value)

    def _pixel_logits(self, query: torch.Tensor, dense: torch.Tensor) -> torch.Tensor:
        """(B, C) query . (B, C, H, W) features / sqrt(C) -> (B, H, W), float32 under any autocast.

        The cursor losses normalise over all H x W pixels (the summed probability is a logsumexp over
        16,384 of them at 128x128); bfloat16's 8 bits of mantissa there would blur the logits by about
        0.4% of their size and round the sums, so the product runs in float32 outside autocast.
        """
        with torch.autocast(device_type=dense.device.type, enabled=False):
            return torch.einsum("bc,bchw->bhw", query.float(), dense.float()) / math.sqrt(dense.shape[1])

    def _click_feature(self, dense: torch.Tensor, click: torch.Tensor) -> torch.Tensor:
        """The (B, C) dense feature at each row's clicked (row, col) pixel."""
        rows = torch.arange(dense.shape[0], device=dense.device)
        return dense[rows, :, click[:, 0], click[:, 1]]

    def forward(self, obs: ObsTensors, teacher: Choices) -> HeadLogits:
        """Every head's logits, each head conditioned on the teacher's values of the earlier ones.

        The dense decoders run only on the rows whose mode reads their cursor (click: the cursor modes,
        release: ASSEMBLE); the other rows' pixel logits are zeros, which no loss reads (the losses
        mask every head to the rows whose mode reads it), so the gradients are those of running them
        on every row. On RC-2 expert data that is about a third of the rows for the click and a tenth
        for the release decoder, and the decoders are most of a training step.
        """
        feature, taps = self.encode(obs)
        gates = active_heads(teacher.mode)
        discrete = {"mode": self.heads["mode"](feature)}
        feature = self._condition(feature, "mode", teacher.mode, gates[:, 0].float())
        for index, name in enumerate(PARAMETERS, start=1):
            discrete[name] = self.heads[name](feature)
            feature = self._condition(feature, name, getattr(teacher, name), gates[:, index].float())
        size = self.config.image_size
        # Pixel logits are float32 whatever autocast makes of the features (see _pixel_logits).
        click = feature.new_zeros(feature.shape[0], size, size, dtype=torch.float32)
        release = feature.new_zeros(feature.shape[0], size, size, dtype=torch.float32)
        rows = gates[:, HEADS.index("click")].nonzero().squeeze(1)
        if rows.numel():
            dense = self.click_decoder([tap[rows] for tap in taps])
            click = click.index_put((rows,), self._pixel_logits(self.click_query(feature[rows]), dense))
            if self.config.conditional:
                clicked = self.click_embed(self._click_feature(dense, teacher.click[rows]))
                feature = feature.index_put((rows,), feature[rows] + clicked)
        rows = gates[:, HEADS.index("release")].nonzero().squeeze(1)
        if rows.numel():
            dense = self.release_decoder([tap[rows] for tap in taps])
            release = release.index_put((rows,), self._pixel_logits(self.release_query(feature[rows]), dense))
        return HeadLogits(discrete, click, release)

    def choose(self, obs: ObsTensors, *, sample: bool, generator: torch.Generator | None = None) -> Choices:
        """The policy's values for every head: argmax, or sampled with `generator` when `sample`.

        Rotation 0 (the identity, which the env refuses) and shape 0 (no brick) are never chosen. The
        dense decoders run only for the rows whose mode reads a click (or a release).
        """
        feature, taps = self.encode(obs)
        batch, device = feature.shape[0], feature.device

        def pick(logits: torch.Tensor) -> torch.Tensor:
            if not sample:
                return logits.argmax(dim=-1)
            return torch.multinomial(logits.softmax(dim=-1), 1, generator=generator).squeeze(1)

        values: dict[str, torch.Tensor] = {"mode": pick(self.heads["mode"](feature))}
        gates = active_heads(values["mode"])
        feature = self._condition(feature, "mode", values["mode"], gates[:, 0].float())
        for index, name in enumerate(PARAMETERS, start=1):
            logits = self.heads[name](feature)
            if name in ("rotation", "shape"):
                logits = logits.clone()
                logits[:, 0] = -math.inf
            values[name] = pick(logits)
            feature = self._condition(feature, name, values[name], gates[:, index].float())
        size = self.config.image_size
        for name in ("click", "release"):
            values[name] = torch.zeros(batch, 2, dtype=torch.int64, device=device)
        rows = gates[:, HEADS.index("click")].nonzero().squeeze(1)
        if rows.numel():
            row_taps = [tap[rows] for tap in taps]
            dense = self.click_decoder(row_taps)
            pixel = pick(self._pixel_logits(self.click_query(feature[rows]), dense).flatten(1))
            values["click"][rows] = torch.stack([pixel // size, pixel % size], dim=1)
            if self.config.conditional:
                feature = feature.clone()
                feature[rows] = feature[rows] + self.click_embed(
                    self._click_feature(dense, values["click"][rows])
                )
            release_rows = gates[rows, HEADS.index("release")].nonzero().squeeze(1)
            if release_rows.numel():
                chosen = rows[release_rows]
                dense = self.release_decoder([tap[release_rows] for tap in row_taps])
                pixel = pick(self._pixel_logits(self.release_query(feature[chosen]), dense).flatten(1))
                values["release"][chosen] = torch.stack([pixel // size, pixel % size], dim=1)
        return Choices(**values)


def _init(module: nn.Module) -> None:
    """ViT-style init: truncated normal (0.02) for linear and embedding weights, zero biases."""
    if isinstance(module, nn.Linear | nn.Embedding):
        nn.init.trunc_normal_(module.weight, std=0.02)
        if isinstance(module, nn.Linear) and module.bias is not None:
            nn.init.zeros_(module.bias)


def parameter_count(model: nn.Module) -> int:
    """Trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
