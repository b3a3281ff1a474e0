"""The episode log's file contract: format id, topics, their JSON schemas and the metadata record names."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

FORMAT = "instructionet-episodes"
FORMAT_VERSION = 1
"""Bumped when a reader of the previous version could misread a file; readers refuse other versions."""

FORMAT_RECORD = "instructionet.format"
"""Metadata record written first: {"format": FORMAT, "version": FORMAT_VERSION}; marks a file as ours."""
RUN_RECORD = "instructionet.run"
"""Metadata record of the run: the writer's metadata plus run_id, episodes and scene_ids."""
EPISODE_RECORD = "instructionet.episode"
"""One metadata record per episode: seed, scene index, env config, steps, scores, time range."""

STEP_NS = 100_000_000
"""Synthetic clock: steps are 100 ms apart, so Foxglove plays an episode at 10 steps per second."""
EPISODE_GAP_NS = 1_000_000_000
"""A second of silence between episodes, so they are told apart on Foxglove's timeline."""

_INT = {"type": "integer"}
_NUM = {"type": "number"}
_BOOL = {"type": "boolean"}
_STR = {"type": "string"}
_PIXEL = {"type": "array", "items": _INT, "minItems": 2, "maxItems": 2, "description": "(row, col)"}

ACTION_SCHEMA: dict[str, Any] = {
    "title": "instructionet.Action",
    "description": "An env action exactly as taken: every field the policy gave (see docs/env.md).",
    "type": "object",
    "properties": {
        "mode": {**_INT, "description": "0 rotate .. 8 done"},
        "rotation": _INT,
        "translation": _INT,
        "shape": _INT,
        "color": _INT,
        "button": _INT,
        "click": _PIXEL,
        "release": _PIXEL,
    },
}


def _object(
    title: str, description: str, properties: dict[str, Any], optional: tuple[str, ...] = ()
) -> dict[str, Any]:
    """A JSON schema of an object whose every message names its episode.

    Foxglove's JSON schema reader takes one plain type per field (no ["object", "null"] unions), so
    a field that may have no value is left out of the message instead, and listed in `optional`.
    """
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": {"episode": _INT, **properties},
        "required": ["episode", *(name for name in properties if name not in optional)],
    }


_TIME = {
    "type": "object",
    "title": "Time",
    "properties": {
        "sec": {**_INT, "minimum": 0},
        "nsec": {**_INT, "minimum": 0, "maximum": 999_999_999},
    },
}

COMPRESSED_IMAGE_SCHEMA: dict[str, Any] = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": _STR,
        # Foxglove decodes a jsonschema string field with base64 content encoding into bytes.
        "data": {**_STR, "contentEncoding": "base64"},
        "format": _STR,
    },
}
"""Foxglove's own JSON schema of CompressedImage; Foxglove's Image panel shows channels of this name."""


@dataclass(frozen=True)
class ChannelSpec:
    """One topic of the log: its schema's name and JSON schema (messages are JSON)."""

    topic: str
    schema_name: str
    schema: dict[str, Any]


OBSERVATION = ChannelSpec("/observation", "foxglove.CompressedImage", COMPRESSED_IMAGE_SCHEMA)
"""The image each action was chosen in (PNG), and after the last step the final image."""
TARGET = ChannelSpec("/target", "foxglove.CompressedImage", COMPRESSED_IMAGE_SCHEMA)
"""The top of the instruction stack the policy saw with each observation (PNG; black when empty)."""
ACTION = ChannelSpec(
    "/action",
    "instructionet.ActionTaken",
    _object(
        "instructionet.ActionTaken",
        "The action taken at a step and its mode's name.",
        {"step": _INT, "name": _STR, "action": ACTION_SCHEMA},
    ),
)
LABEL = ChannelSpec(
    "/expert",
    "instructionet.ExpertLabel",
    _object(
        "instructionet.ExpertLabel",
        "The expert's label of the step's state (the supervision); no label when the rollout did not label.",
        {
            "step": _INT,
            "labelled": _BOOL,
            "label": {
                "type": "object",
                "properties": {"valid": _BOOL, "kind": _STR, "action": ACTION_SCHEMA, "reason": _STR},
                "required": ["valid", "kind", "action", "reason"],
            },
        },
        optional=("label",),
    ),
)
STEP = ChannelSpec(
    "/step",
    "instructionet.StepResult",
    _object(
        "instructionet.StepResult",
        "What the env answered to the step's action.",
        {
            "step": _INT,
            "reward": _NUM,
            "terminated": _BOOL,
            "truncated": _BOOL,
            "gave_up": _BOOL,
            "ok": _BOOL,
            "code": _STR,
            "reason": _STR,
            "mode": {**_STR, "description": "the action's mode, empty when the action was malformed"},
            "phase": _INT,
            "stack_size": _INT,
            "policy_version": _INT,
            "expert_seconds": _NUM,
        },
    ),
)
SCORES = ChannelSpec(
    "/scores",
    "instructionet.EpisodeScores",
    _object(
        "instructionet.EpisodeScores",
        "The env's final scores of an episode (F1b, F1e, F1a, AED) and how it ended.",
        {
            "steps": _INT,
            "f1b": _NUM,
            "f1e": _NUM,
            "f1a": _NUM,
            "aed": _NUM,
            "terminated": _BOOL,
            "truncated": _BOOL,
            "gave_up": _BOOL,
        },
    ),
)

CHANNELS: tuple[ChannelSpec, ...] = (OBSERVATION, TARGET, ACTION, LABEL, STEP, SCORES)
