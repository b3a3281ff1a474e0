"""Rollout Steps -> wire Transitions (zstd images, packed masks) and back to what `collate` takes."""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import zstandard

from common.env.spaces import Mode
from common.expert.state import ExpertLabel
from common.wire.messages import DIGEST_BYTES, InstructionImage, SampleBatch, Transition, TransitionBatch

if TYPE_CHECKING:
    from common.rollout.episode import Step

ZSTD_LEVEL = 1
"""Fast and enough: a flat-shaded 128x128 view shrinks from 48 KiB to a few KiB (the replay's level)."""

LABEL_FIELDS = ("mode", "rotation", "translation", "shape", "color", "button")

_local = threading.local()  # zstd contexts are not thread-safe; one pair per thread


def _zstd() -> tuple[zstandard.ZstdCompressor, zstandard.ZstdDecompressor]:
    if not hasattr(_local, "pair"):
        _local.pair = (zstandard.ZstdCompressor(level=ZSTD_LEVEL), zstandard.ZstdDecompressor())
    pair: tuple[zstandard.ZstdCompressor, zstandard.ZstdDecompressor] = _local.pair
    return pair


def instruction_digest(image: np.ndarray) -> bytes:
    """blake2b-128 of an instruction image's bytes, or b"" for the empty stack's all-zero image."""
    raw = np.ascontiguousarray(image, dtype=np.uint8)
    return b"" if not raw.any() else hashlib.blake2b(raw.tobytes(), digest_size=DIGEST_BYTES).digest()


def compress_image(image: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 image as one zstd frame of its raw row-major bytes."""
    return _zstd()[0].compress(np.ascontiguousarray(image, dtype=np.uint8).tobytes())


def decompress_image(data: bytes, shape: Sequence[int]) -> np.ndarray:
    """The image `compress_image` made `data` from.

    Raises:
        ValueError: `data` is not a zstd frame of exactly that many bytes.
    """
    size = int(np.prod(shape))
    try:
        raw = _zstd()[1].decompress(data, max_output_size=size)
    except zstandard.ZstdError as exc:
        raise ValueError(f"an image is not a zstd frame: {exc}") from None
    if len(raw) != size:
        raise ValueError(f"an image decompressed to {len(raw)} bytes, {tuple(shape)} needs {size}")
    return np.frombuffer(raw, np.uint8).reshape(tuple(shape))


def transition_from_step(step: Step) -> tuple[Transition, InstructionImage | None]:
    """The wire form of a labelled step, and its instruction image (None for the empty stack).

    Raises:
        ValueError: the step has no valid expert label (only those are training targets).
    """
    label = step.expert
    if label is None or not label.valid:
        raise ValueError(f"step {step.episode_id}/{step.index} has no valid expert label to train on")
    observation = step.observation
    image = np.ascontiguousarray(observation["image"], dtype=np.uint8)
    target = np.ascontiguousarray(observation["target_image"], dtype=np.uint8)
    digest = instruction_digest(target)
    recolor = observation.get("recolor")
    action = label.action
    transition = Transition(
        episode_id=int(step.episode_id),
        index=int(step.index),
        image_shape=tuple(int(n) for n in image.shape),
        image=compress_image(image),
        instruction=digest,
        phase=int(observation["phase"]),
        recolor=None if recolor is None else (int(recolor[0]), int(recolor[1])),
        **{key: int(action[key]) for key in LABEL_FIELDS},
        click=tuple(int(v) for v in np.asarray(action["click"])),
        release=tuple(int(v) for v in np.asarray(action["release"])),
        click_mask=np.packbits(np.asarray(label.click_mask, dtype=bool)).tobytes(),
        release_mask=np.packbits(np.asarray(label.release_mask, dtype=bool)).tobytes(),
        policy_version=int(step.policy_version),
        reward=float(step.reward),
        terminated=bool(step.terminated),
        truncated=bool(step.truncated),
        gave_up=bool(step.gave_up),
    )
    instruction = InstructionImage(int(step.episode_id), digest, compress_image(target)) if digest else None
    return transition, instruction


def batch_from_steps(actor_run_id: str, seq: int, steps: Iterable[Step]) -> TransitionBatch:
    """One TransitionBatch of the labelled steps, each instruction image in it once."""
    transitions: list[Transition] = []
    instructions: dict[tuple[int, bytes], InstructionImage] = {}
    for step in steps:
        transition, instruction = transition_from_step(step)
        transitions.append(transition)
        if instruction is not None:
            instructions.setdefault((instruction.episode_id, instruction.digest), instruction)
    return TransitionBatch(actor_run_id, seq, tuple(transitions), tuple(instructions.values()))


def training_pair(
    transition: Transition, instructions: Mapping[tuple[int, bytes], InstructionImage]
) -> tuple[dict[str, Any], ExpertLabel]:
    """The (observation dict, ExpertLabel) that `common.policy.batch.collate` takes.

    Args:
        transition: one wire transition.
        instructions: (episode_id, digest) -> its instruction image (what the batch carried).

    Raises:
        ValueError: a missing instruction image, or an image that does not decompress to its shape.
    """
    shape = transition.image_shape
    height, width, _ = shape
    if transition.instruction:
        found = instructions.get((transition.episode_id, transition.instruction))
        if found is None:
            raise ValueError(f"transition {transition.episode_id}/{transition.index}: no instruction image")
        target = decompress_image(found.image, shape)
    else:
        target = np.zeros(shape, np.uint8)
    observation: dict[str, Any] = {
        "image": decompress_image(transition.image, shape),
        "target_image": target,
        "phase": transition.phase,
    }
    if transition.recolor is not None:
        observation["recolor"] = np.array(transition.recolor, dtype=np.int64)
    action: dict[str, Any] = {key: getattr(transition, key) for key in LABEL_FIELDS}
    action["click"] = np.array(transition.click, dtype=np.int64)
    action["release"] = np.array(transition.release, dtype=np.int64)
    click_mask, release_mask = (
        np.unpackbits(np.frombuffer(mask, np.uint8), count=height * width).reshape(height, width).astype(bool)
        for mask in (transition.click_mask, transition.release_mask)
    )
    kind = Mode(transition.mode).name.lower() if 0 <= transition.mode < len(Mode) else "unknown"
    return observation, ExpertLabel(True, kind, action, click_mask, release_mask)


def training_pairs(batch: TransitionBatch | SampleBatch) -> list[tuple[dict[str, Any], ExpertLabel]]:
    """`training_pair` of every transition of a batch, in order."""
    instructions = {(i.episode_id, i.digest): i for i in batch.instructions}
    return [training_pair(t, instructions) for t in batch.transitions]
