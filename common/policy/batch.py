"""PolicyBatch, the training batch the losses take, and collate() from (observation, ExpertLabel) pairs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from common.env.spaces import MODE_KEYS, Mode
from common.errors import PolicyError
from common.expert.state import ExpertLabel
from common.policy.config import PolicyConfig
from common.policy.network import PARAMETERS, Choices, head_sizes
from common.policy.obs import ObsTensors, observation_tensors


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


def _field(action: Mapping[str, Any], key: str, size: int, row: int) -> int:
    value = int(np.asarray(action[key]))
    if not 0 <= value < size:
        raise PolicyError(f"label {row}: {key} {value} is outside the head's 0..{size - 1}")
    return value


def collate(
    items: Sequence[tuple[Mapping[str, Any], ExpertLabel]],
    config: PolicyConfig,
    device: torch.device | str = "cpu",
) -> PolicyBatch:
    """Stack (observation dict, expert label) pairs into a PolicyBatch on `device`.

    Args:
        items: what a rollout stores per step: `Step.observation` and `Step.expert`.
        config: the model's config (image size, head sizes, recolor).
        device: where the tensors go.

    Raises:
        PolicyError: an empty batch, an invalid (TERMINATE EARLY) label, a label value outside its
            head, a mask of the wrong size, or an empty mask where the expert's mode needs a pixel.
    """
    if not items:
        raise PolicyError("collate needs at least one (observation, label) pair")
    size = config.image_size
    sizes = head_sizes(config)
    values: dict[str, list[int]] = {name: [] for name in ("mode", *PARAMETERS)}
    pixels: dict[str, list[np.ndarray]] = {"click": [], "release": []}
    masks: dict[str, list[np.ndarray]] = {"click": [], "release": []}
    for row, (_, label) in enumerate(items):
        if not label.valid:
            raise PolicyError(
                f"label {row} is a {label.kind!r} label (the expert gave up); it cannot supervise"
            )
        for name in values:
            values[name].append(_field(label.action, name, sizes[name], row))
        mode = Mode(values["mode"][-1])
        for name in ("click", "release"):
            mask = np.asarray(getattr(label, f"{name}_mask"), dtype=bool)
            if mask.shape != (size, size):
                raise PolicyError(
                    f"label {row}: {name}_mask is {mask.shape}, the model's images {size}x{size}"
                )
            if name in MODE_KEYS[mode] and not mask.any():
                raise PolicyError(
                    f"label {row}: {mode.name.lower()} needs a {name} pixel but its mask is empty"
                )
            pixel = np.asarray(label.action[name], dtype=np.int64)
            if pixel.shape != (2,) or not ((0 <= pixel) & (pixel < size)).all():
                raise PolicyError(
                    f"label {row}: {name} {pixel.tolist()} is not a pixel of a {size}x{size} image"
                )
            pixels[name].append(pixel)
            masks[name].append(mask)
    obs = observation_tensors(
        [obs for obs, _ in items], image_size=size, recolor=config.recolor, device=device
    )
    expert = Choices(
        **{name: torch.tensor(column, dtype=torch.int64, device=device) for name, column in values.items()},
        **{name: torch.from_numpy(np.stack(column)).to(device) for name, column in pixels.items()},
    )
    click_mask, release_mask = (
        torch.from_numpy(np.stack(masks[name])).to(device) for name in ("click", "release")
    )
    return PolicyBatch(obs, expert, click_mask, release_mask)
