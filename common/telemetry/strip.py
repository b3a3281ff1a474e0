"""A picture of a logged episode: the target, then a row of frames with steps and actions (paper fig. 4)."""

from __future__ import annotations

from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from common.env.spaces import MODE_KEYS, Mode
from common.telemetry.mcap_reader import RecordedEpisode

MAX_FRAMES = 16
TILE = 128
"""Frames are drawn at least this large (smaller observations are scaled up by a whole factor)."""
PAD = 6
GAP = 18
"""Extra space between the target and the episode's frames."""
CAPTION = 30
"""Two lines of text under each tile."""
_BACKGROUND = (255, 255, 255)
_TEXT = (0, 0, 0)
_FAILED = (200, 0, 0)
_CLICK = (255, 0, 0)
_RELEASE = (0, 90, 255)


def frame_indices(frames: int, max_frames: int = MAX_FRAMES) -> list[int]:
    """At most `max_frames` frame indices spread evenly over 0..frames-1, the first and the last kept."""
    if frames <= max_frames:
        return list(range(frames))
    return sorted({int(round(i)) for i in np.linspace(0, frames - 1, max_frames)})


def tile_size(image_size: int) -> int:
    """The drawn size of an image_size observation: scaled up by a whole factor to at least TILE."""
    return image_size * max(1, -(-TILE // image_size))


def strip_size(tiles: int, image_size: int) -> tuple[int, int]:
    """(width, height) of a strip of `tiles` frames plus the target."""
    size = tile_size(image_size)
    return PAD + (tiles + 1) * (size + PAD) + GAP, PAD + size + CAPTION + PAD


def _tile(image: np.ndarray, size: int) -> Image.Image:
    return Image.fromarray(image).resize((size, size), Image.Resampling.NEAREST)


def _marks(draw: ImageDraw.ImageDraw, origin: tuple[int, int], action: dict[str, Any], scale: float) -> None:
    """Circle the pixels the action's mode reads (a malformed action's fields are left alone)."""
    try:
        mode: Any = action.get("mode")
        keys = MODE_KEYS[Mode(mode)]
    except (TypeError, ValueError):
        return
    for key, rgb in (("click", _CLICK), ("release", _RELEASE)):
        pixel = np.asarray(action.get(key))
        if key in keys and pixel.shape == (2,) and np.issubdtype(pixel.dtype, np.integer):
            x, y = origin[0] + (pixel[1] + 0.5) * scale, origin[1] + (pixel[0] + 0.5) * scale
            draw.ellipse((x - 4, y - 4, x + 4, y + 4), outline=rgb, width=2)


def episode_strip(episode: RecordedEpisode, max_frames: int = MAX_FRAMES) -> Image.Image:
    """The target (the first observation: the assembly to rebuild) and up to `max_frames` frames.

    Each frame is captioned with its step number and the action taken in it (in red with the env's
    code when it failed); the clicked and released pixels are circled (red and blue). The last frame
    is the final observation when it was logged, captioned with the final F1a.
    """
    if not episode.observations:
        raise ValueError("the episode has no frames (read it with images=True)")
    image_size = episode.observations[0].shape[0]
    size = tile_size(image_size)
    scale = size / image_size
    chosen = frame_indices(len(episode.observations), max_frames)
    sheet = Image.new("RGB", strip_size(len(chosen), image_size), _BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    sheet.paste(_tile(episode.observations[0], size), (PAD, PAD))
    caption_y = PAD + size + 3
    draw.text((PAD, caption_y), "target", fill=_TEXT)
    draw.text((PAD, caption_y + 13), f"scene {episode.entry.scene_index}", fill=_TEXT)
    for slot, frame in enumerate(chosen):
        x = PAD + (slot + 1) * (size + PAD) + GAP
        sheet.paste(_tile(episode.observations[frame], size), (x, PAD))
        if frame < len(episode.steps):
            step = episode.steps[frame]
            draw.text((x, caption_y), f"{frame}: {step.name}", fill=_TEXT)
            if not step.result["ok"]:
                draw.text((x, caption_y + 13), step.result["code"], fill=_FAILED)
            _marks(draw, (x, PAD), step.action, scale)
        else:
            draw.text((x, caption_y), f"{frame}: end", fill=_TEXT)
            draw.text((x, caption_y + 13), f"F1a {episode.scores['f1a']:.2f}", fill=_TEXT)
    return sheet
