"""Observation preprocessing shared by every consumer: env observation dicts -> the model's tensors."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from common.errors import PolicyError


@dataclass(frozen=True)
class ObsTensors:
    """A batch of observations as the network reads them.

    Attributes:
        image: (B, 3, H, W) float32 in [0, 1], the current scene.
        target_image: (B, 3, H, W) float32 in [0, 1], the top instruction image (zeros: empty stack).
        phase: (B,) int64, 0 break, 1 make.
        recolor: (B, 2) int64 (from, to) palette indices, or None without selective modification.
    """

    image: torch.Tensor
    target_image: torch.Tensor
    phase: torch.Tensor
    recolor: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.phase.shape[0])

    def to(self, device: torch.device | str) -> ObsTensors:
        """The same batch on `device`."""
        return ObsTensors(
            self.image.to(device),
            self.target_image.to(device),
            self.phase.to(device),
            None if self.recolor is None else self.recolor.to(device),
        )

    def index(self, rows: torch.Tensor) -> ObsTensors:
        """The batch of the selected rows."""
        return ObsTensors(
            self.image[rows],
            self.target_image[rows],
            self.phase[rows],
            None if self.recolor is None else self.recolor[rows],
        )


def _images(observations: Sequence[Mapping[str, Any]], key: str, size: int) -> np.ndarray:
    images = np.stack([np.asarray(obs[key]) for obs in observations])
    if images.dtype != np.uint8 or images.shape[1:] != (size, size, 3):
        raise PolicyError(
            f"{key} must be uint8 images of shape ({size}, {size}, 3), got {images.dtype} {images.shape[1:]}"
        )
    return images


def images_to_float(images: torch.Tensor) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float32 in [0, 1] (on the images' device)."""
    return images.permute(0, 3, 1, 2).float().div_(255.0)


def observation_tensors(
    observations: Sequence[Mapping[str, Any]],
    *,
    image_size: int,
    recolor: bool,
    device: torch.device | str = "cpu",
) -> ObsTensors:
    """Stack env observation dicts into an ObsTensors on `device`.

    Images travel to the device as uint8 and become float there (a quarter of the bytes).

    Args:
        observations: the env's observation dicts (image, target_image, phase and, with
            `recolor`, recolor).
        image_size: the model's image size.
        recolor: read the selective-modification `recolor` pair.
        device: where the tensors go.

    Raises:
        PolicyError: an empty batch, a missing key, or images of the wrong size or dtype.
    """
    if not observations:
        raise PolicyError("observation_tensors needs at least one observation")
    keys = ("image", "target_image", "phase", *(("recolor",) if recolor else ()))
    for key in keys:
        if any(key not in obs for obs in observations):
            raise PolicyError(f"every observation needs {key!r} (keys: {sorted(observations[0])})")
    image = torch.from_numpy(_images(observations, "image", image_size)).to(device)
    target = torch.from_numpy(_images(observations, "target_image", image_size)).to(device)
    phase = torch.tensor([int(obs["phase"]) for obs in observations], dtype=torch.int64, device=device)
    pairs = None
    if recolor:
        pairs = torch.tensor(
            np.stack([np.asarray(obs["recolor"], dtype=np.int64) for obs in observations]), device=device
        )
        if pairs.shape[1:] != (2,):
            raise PolicyError(f"recolor must be a (from, to) pair, got shape {tuple(pairs.shape[1:])}")
    return ObsTensors(images_to_float(image), images_to_float(target), phase, pairs)
