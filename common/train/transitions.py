"""Labelled rollout Steps -> wire Transitions (zstd images, packed masks), as actors and the Trainer send."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from common.rollout.episode import Step
from common.wire.images import compress_image, instruction_digest
from common.wire.messages import InstructionImage, Transition, TransitionBatch

LABEL_FIELDS = ("mode", "rotation", "translation", "shape", "color", "button")
"""The expert's discrete label, one int field of a Transition each."""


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
