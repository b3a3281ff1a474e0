"""JSON forms of what an episode log holds: env actions (exact, for replay), expert labels, PNG images."""

from __future__ import annotations

import base64
import io
import json
from collections.abc import Mapping
from typing import Any

import numpy as np
from PIL import Image

from common.expert.state import ExpertLabel


def dumps(value: Any) -> bytes:
    """Compact JSON; NaN and infinities are refused, since they are not JSON and Foxglove rejects them."""
    return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()


def _plain(name: str, value: Any) -> Any:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    elif isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(name, v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise ValueError(f"cannot record action field {name!r}: {value!r} ({type(value).__name__})")


def encode_action(action: Mapping[str, Any]) -> dict[str, Any]:
    """An env action as JSON values, field for field (numpy integers and pixel arrays become ints and lists).

    No field is cast or dropped: a malformed action (a float mode, a bool) is recorded as it was, so
    replaying it fails in the env exactly as the original did.
    """
    return {str(key): _plain(str(key), value) for key, value in action.items()}


def decode_action(fields: Mapping[str, Any]) -> dict[str, Any]:
    """The action `encode_action` recorded: integer lists (pixels) back as int64 arrays, the rest as is."""
    action: dict[str, Any] = {}
    for key, value in fields.items():
        is_ints = isinstance(value, list) and all(type(v) is int for v in value)
        action[key] = np.asarray(value, dtype=np.int64) if is_ints and value else value
    return action


def encode_label(label: ExpertLabel) -> dict[str, Any]:
    """valid, kind, action and reason of an expert label (not its masks: the expert recomputes them)."""
    return {
        "valid": bool(label.valid),
        "kind": label.kind,
        "action": encode_action(label.action),
        "reason": label.reason,
    }


def png(image: np.ndarray) -> bytes:
    """An (H, W, 3) uint8 image as PNG bytes."""
    buffer = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image, dtype=np.uint8)).save(buffer, format="PNG")
    return buffer.getvalue()


def compressed_image(image: np.ndarray, time_ns: int, frame_id: str) -> dict[str, Any]:
    """A foxglove.CompressedImage message in its JSON form (PNG data in base64)."""
    sec, nsec = divmod(time_ns, 1_000_000_000)
    return {
        "timestamp": {"sec": sec, "nsec": nsec},
        "frame_id": frame_id,
        "data": base64.b64encode(png(image)).decode("ascii"),
        "format": "png",
    }


def decode_image(message: Mapping[str, Any]) -> np.ndarray:
    """The (H, W, 3) uint8 image of a CompressedImage message."""
    data = base64.b64decode(message["data"], validate=True)
    with Image.open(io.BytesIO(data)) as image:
        return np.asarray(image.convert("RGB"))
