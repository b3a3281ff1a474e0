"""PolicyBatch, the training batch the losses take, and collate(): wire Transitions straight to tensors."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from common.errors import BadRowError, PolicyError
from common.policy.config import PolicyConfig
from common.policy.network import PARAMETERS, Choices
from common.policy.obs import ObsTensors, images_to_float
from common.wire.images import decompress_image
from common.wire.messages import InstructionImage, Transition
from common.wire.validate import Limits, check_rows

LABELS = ("mode", *PARAMETERS)
"""The discrete label of every row, one Transition field and one head each."""


@dataclass(frozen=True)
class PolicyBatch:
    """Observations with the expert's labels.

    Attributes:
        obs: the observations as the network reads them.
        expert: the expert's action per row: the label of every discrete head, and the teacher-forcing
            values (its click and release pixels condition the later heads in training).
        click_mask: (B, H, W) bool, every equally correct click (rows whose mode reads no click: empty).
        release_mask: (B, H, W) bool, every equally correct release (empty unless ASSEMBLE).
    """

    obs: ObsTensors
    expert: Choices
    click_mask: torch.Tensor
    release_mask: torch.Tensor

    def __len__(self) -> int:
        return len(self.obs)

    def to(self, device: torch.device | str) -> PolicyBatch:
        """The same batch on `device`."""
        return PolicyBatch(
            self.obs.to(device),
            self.expert.to(device),
            self.click_mask.to(device),
            self.release_mask.to(device),
        )


def collate(
    transitions: Sequence[Transition],
    instructions: Iterable[InstructionImage],
    config: PolicyConfig,
    device: torch.device | str = "cpu",
) -> PolicyBatch:
    """Decompress wire transitions into one PolicyBatch on `device`, every field stacked once.

    Each distinct instruction image is decompressed once, however many rows show it; masks are
    unpacked for the whole batch in one call. Images travel to the device as uint8. The rows are
    first checked with the replay's own check (`common.wire.validate.check_rows`) at the model's
    sizes, so a learner takes what a replay with those limits takes.

    Args:
        transitions: the rows (a TransitionBatch's or a SampleBatch's).
        instructions: the instruction images they name, by (episode_id, digest); more are ignored.
        config: the model's config (image size, head sizes, recolor).
        device: where the tensors go.

    Raises:
        PolicyError: an empty batch, an image of another size than the model's or that does not
            decompress, a missing instruction image, a missing recolor pair or one outside the palette,
            a label outside its head, or an empty mask where the expert's mode needs a pixel. The
            message names the row.
    """
    if not transitions:
        raise PolicyError("collate needs at least one transition")
    size = config.image_size
    shape = (size, size, 3)
    instructions = tuple(instructions)
    try:
        check_rows(transitions, instructions, limits_of(config))
    except BadRowError as exc:
        raise PolicyError(str(exc)) from None
    rows = len(transitions)
    images = np.empty((rows, *shape), np.uint8)
    targets = np.zeros((rows, *shape), np.uint8)  # the empty stack's image is zeros
    named = {(i.episode_id, i.digest): i for i in instructions}
    decoded: dict[tuple[int, bytes], np.ndarray] = {}
    for row, t in enumerate(transitions):
        try:
            images[row] = decompress_image(t.image, shape)
            if t.instruction:
                key = (t.episode_id, t.instruction)
                if key not in decoded:
                    decoded[key] = decompress_image(named[key].image, shape)
                targets[row] = decoded[key]
        except ValueError as exc:  # a frame whose header and blocks are sound but whose data is not
            raise PolicyError(f"row {row} (transition {t.episode_id}/{t.index}): {exc}") from None
    labels = np.array([[getattr(t, name) for name in LABELS] for t in transitions], np.int64)
    pixels, masks = {}, {}
    for name in ("click", "release"):
        pixel = np.array([getattr(t, name) for t in transitions], np.int64)
        packed = np.frombuffer(b"".join(getattr(t, f"{name}_mask") for t in transitions), np.uint8)
        mask = np.unpackbits(packed.reshape(rows, -1), axis=1, count=size * size).reshape(rows, size, size)
        pixels[name], masks[name] = pixel, mask.view(bool)
    recolor = None
    if config.recolor:
        recolor = torch.tensor([t.recolor for t in transitions], dtype=torch.int64, device=device)
    obs = ObsTensors(
        images_to_float(torch.from_numpy(images).to(device)),
        images_to_float(torch.from_numpy(targets).to(device)),
        torch.tensor([t.phase for t in transitions], dtype=torch.int64, device=device),
        recolor,
    )
    columns = np.ascontiguousarray(labels.T)
    expert = Choices(
        **{name: torch.from_numpy(columns[column]).to(device) for column, name in enumerate(LABELS)},
        **{name: torch.from_numpy(pixel).to(device) for name, pixel in pixels.items()},
    )
    return PolicyBatch(
        obs,
        expert,
        torch.from_numpy(masks["click"]).to(device),
        torch.from_numpy(masks["release"]).to(device),
    )


def limits_of(config: PolicyConfig) -> Limits:
    """What a row must hold for a model of `config` to train on it (`common.wire.validate.Limits`)."""
    size = config.image_size
    return Limits(config.num_shapes, config.num_colors, (size, size, 3), config.recolor)
