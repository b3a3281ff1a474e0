"""Validation at the edge: whether every row of a batch can be trained on, from sizes and headers alone.

One check serves both ends. The replay runs it on each TransitionBatch before it journals or
acknowledges it, and on each journaled batch it restores; `common.policy.batch.collate` runs it with
the model's own sizes before it decompresses anything, so a row the replay took fails at a learner
only for that model's narrower heads or for compressed blocks that do not decode. It decompresses
nothing: an image is checked by its zstd frame's header and block
headers (`images.check_image_frame`), a mask by its length and its bits. It adds to what every
`Transition` already holds by construction (messages.py: an (H, W, 3) shape, pixels inside the image,
mask lengths), and checks those again, so that it also holds for rows built without the constructor.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from common.errors import BadRowError
from common.wire.codec import excerpt
from common.wire.images import check_image_frame
from common.wire.labels import BUTTONS, MAX_PALETTE, MODE_KEYS, ROTATIONS, SHAPES, TRANSLATIONS, Mode
from common.wire.messages import InstructionImage, Transition

LABELS = ("mode", "rotation", "translation", "shape", "color", "button")
"""The discrete label of every row: one Transition field and one head each."""

NEEDS = {name: frozenset(mode for mode in Mode if name in MODE_KEYS[mode]) for name in ("click", "release")}
"""The modes whose label reads a click (release) pixel, so whose mask must hold one."""


@dataclass(frozen=True)
class Limits:
    """What a row that can be trained on may hold.

    The defaults are the widest any run has (the replay's, which knows no model): the catalog's shapes
    and the largest palette, any (H, W, 3) image, a recolor pair optional. `collate` passes the
    model's sizes.

    Attributes:
        shapes: the shape head's size (class ids 0..shapes-1).
        colors: the colour head's size, the palette (also bounds a recolor pair's indices).
        image_shape: the (H, W, 3) every image must have (None: any).
        recolor: every row must carry a (from, to) recolor pair (a model with recolor tokens).
    """

    shapes: int = SHAPES
    colors: int = MAX_PALETTE
    image_shape: tuple[int, int, int] | None = None
    recolor: bool = False

    @property
    def heads(self) -> dict[str, int]:
        """The size of each head in LABELS."""
        return {
            "mode": len(Mode),
            "rotation": ROTATIONS,
            "translation": TRANSLATIONS,
            "shape": self.shapes,
            "color": self.colors,
            "button": BUTTONS,
        }


def check_rows(
    transitions: Sequence[Transition], instructions: Iterable[InstructionImage], limits: Limits = Limits()
) -> None:
    """Refuse the first row of `transitions` that cannot be trained on under `limits`.

    A row can be trained on when its image shape is the one `limits` asks (if any); every label is
    inside its head; its pixels are inside the image; its masks are ceil(H*W/8) bytes, and the mask of
    each cursor its mode reads holds a pixel; its recolor pair (if any, and there must be one where
    `limits.recolor`) indexes the palette; its image and its instruction image (which `instructions`
    holds, by episode and digest) are zstd frames of exactly H*W*3 bytes (`check_image_frame`).
    Instruction images no row refers to are not looked at.

    Raises:
        BadRowError: naming the row's index, the field and what is wrong (received values quoted
            in at most `codec.EXCERPT` characters).
    """
    heads = limits.heads
    named = {(i.episode_id, i.digest): i for i in instructions}
    checked: set[tuple[tuple[int, bytes], tuple[int, ...]]] = set()  # instruction images already checked
    for row, t in enumerate(transitions):
        found = _fault(t, heads, limits)
        if found is None and t.instruction:
            key = (t.episode_id, t.instruction)
            if key not in named:
                found = "instruction", "its instruction image is not in the batch", True
            elif (key, tuple(t.image_shape)) not in checked:
                try:
                    check_image_frame(named[key].image, t.image_shape)
                except ValueError as exc:
                    found = "instruction", f"its instruction image: {exc}", True
                checked.add((key, tuple(t.image_shape)))
        if found is not None:
            field, problem, identified = found
            where = f"row {row} (transition {t.episode_id}/{t.index})" if identified else f"row {row}"
            raise BadRowError(row, field, f"{where}: {problem}")


def _fault(t: Transition, heads: dict[str, int], limits: Limits) -> tuple[str, str, bool] | None:
    """Why one row cannot be trained on (its instruction image aside), or None.

    Returns (field, problem, whether the message names the transition as well as the row).
    """
    shape = tuple(t.image_shape)
    if len(shape) != 3 or shape[2] != 3 or min(shape) < 1:
        return "image_shape", f"image_shape {excerpt(shape)} is not (H, W, 3)", True
    if limits.image_shape is not None and shape != limits.image_shape:
        return "image_shape", f"a {excerpt(shape)} image, the model reads {limits.image_shape}", True
    for name in LABELS:
        value = getattr(t, name)
        if not 0 <= value < heads[name]:
            return name, f"{name} {excerpt(value)} is outside the head's 0..{heads[name] - 1}", False
    height, width, _ = shape
    packed, padding = (height * width + 7) // 8, -(height * width) % 8
    for name in ("click", "release"):
        pixel = getattr(t, name)
        if len(pixel) != 2 or not (0 <= pixel[0] < height and 0 <= pixel[1] < width):
            return name, f"{name} {excerpt(pixel)} is not a pixel of a {height}x{width} image", False
        mask = getattr(t, f"{name}_mask")
        if len(mask) != packed:
            return f"{name}_mask", f"{name}_mask is {len(mask)} bytes, {height}x{width} needs {packed}", False
        if t.mode in NEEDS[name] and not int.from_bytes(mask, "big") >> padding:  # padding bits aside
            mode = Mode(t.mode).name.lower()
            return f"{name}_mask", f"{mode} needs a {name} pixel but its mask is empty", False
    if t.recolor is not None:
        if len(t.recolor) != 2 or not all(0 <= i < limits.colors for i in t.recolor):
            palette = f"0..{limits.colors - 1}"
            return "recolor", f"recolor {excerpt(t.recolor)} is not a (from, to) pair in {palette}", False
    elif limits.recolor:
        return "recolor", "the model reads a recolor (from, to) pair, the row has none", False
    try:
        check_image_frame(t.image, shape)
    except ValueError as exc:
        return "image", str(exc), True
    return None
