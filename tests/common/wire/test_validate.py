"""Validation at the edge: rows refused by index and field, from sizes and headers; the tables agree."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from common.errors import BadRowError
from common.wire.images import compress_image, instruction_digest
from common.wire.labels import MAX_PALETTE, SHAPES, Mode
from common.wire.messages import InstructionImage, Transition
from common.wire.validate import LABELS, NEEDS, Limits, check_rows

SHAPE = (8, 8, 3)
PACKED = 8 * 8 // 8


def _mask(*pixels: tuple[int, int], shape: tuple[int, ...] = SHAPE) -> bytes:
    mask = np.zeros(shape[:2], bool)
    for pixel in pixels:
        mask[pixel] = True
    return np.packbits(mask).tobytes()


def _row(mode: Mode, episode: int = 0, target: np.ndarray | None = None, **changes: Any) -> Transition:
    """A row as an actor sends it: the masks its mode needs hold its pixels."""
    image = np.full(SHAPE, 40 + int(mode), np.uint8)
    fields: dict[str, Any] = {
        "episode_id": episode,
        "index": int(mode),
        "image_shape": SHAPE,
        "image": compress_image(image),
        "instruction": b"" if target is None else instruction_digest(target),
        "phase": 1,
        "recolor": None,
        "mode": int(mode),
        "rotation": 3,
        "translation": 7,
        "shape": 5,
        "color": 2,
        "button": 1,
        "click": (1, 2),
        "release": (3, 4) if mode in NEEDS["release"] else (0, 0),
        "click_mask": _mask((1, 2)) if mode in NEEDS["click"] else _mask(),
        "release_mask": _mask((3, 4)) if mode in NEEDS["release"] else _mask(),
        "policy_version": 0,
        "reward": 0.0,
        "terminated": False,
        "truncated": False,
        "gave_up": False,
    }
    return Transition(**{**fields, **changes})


TARGET = np.full(SHAPE, 7, np.uint8)
INSTRUCTION = InstructionImage(0, instruction_digest(TARGET), compress_image(TARGET))


def _batch() -> list[Transition]:
    return [_row(mode, target=TARGET if mode % 2 else None) for mode in Mode]


def _refused(
    rows: list[Transition], limits: Limits | None = None, instructions: tuple = (INSTRUCTION,)
) -> BadRowError:
    with pytest.raises(BadRowError) as caught:
        check_rows(rows, instructions, Limits() if limits is None else limits)
    return caught.value


def _with(row: int, **changes: Any) -> list[Transition]:
    rows = _batch()
    rows[row] = replace(rows[row], **changes)
    return rows


def test_rows_of_every_mode_with_their_instruction_images_pass() -> None:
    check_rows(_batch(), (INSTRUCTION,))
    check_rows(_batch(), (INSTRUCTION,), Limits(shapes=6, colors=3, image_shape=SHAPE))
    paired = [replace(t, recolor=(0, 2)) for t in _batch()]
    check_rows(paired, (INSTRUCTION,), Limits(colors=3, recolor=True))
    check_rows([], ())


@pytest.mark.parametrize(
    ("name", "value", "head"),
    [
        ("mode", 9, 9),
        ("mode", -1, 9),
        ("rotation", 24, 24),
        ("translation", 30, 30),
        ("shape", SHAPES, SHAPES),
        ("color", MAX_PALETTE, MAX_PALETTE),
        ("button", 2, 2),
    ],
)
def test_a_label_outside_its_head_is_refused_by_row_and_field(name: str, value: int, head: int) -> None:
    found = _refused(_with(3, **{name: value}))
    assert (found.row, found.field) == (3, name)
    assert str(found) == f"row 3: {name} {value} is outside the head's 0..{head - 1}"


def test_the_models_heads_are_narrower_than_the_wires() -> None:
    found = _refused(_with(2, color=5), Limits(colors=5))
    assert (found.row, found.field) == (2, "color") and "0..4" in str(found)
    assert _refused(_with(2, shape=6), Limits(shapes=6)).field == "shape"


@pytest.mark.parametrize(("mode", "name"), [(m, n) for n in ("click", "release") for m in sorted(NEEDS[n])])
def test_an_empty_mask_where_the_mode_reads_that_cursor_is_refused(mode: Mode, name: str) -> None:
    found = _refused(_with(int(mode), **{f"{name}_mask": _mask()}))
    assert (found.row, found.field) == (int(mode), f"{name}_mask")
    assert str(found) == f"row {int(mode)}: {mode.name.lower()} needs a {name} pixel but its mask is empty"


def test_an_empty_mask_where_the_mode_reads_no_cursor_passes() -> None:
    assert Mode.INSERT not in NEEDS["click"] and Mode.ROTATE not in NEEDS["release"]
    check_rows([_row(Mode.INSERT), _row(Mode.ROTATE)], ())


def test_padding_bits_do_not_make_a_mask_hold_a_pixel() -> None:
    odd = (3, 3, 3)  # 9 pixels: 2 bytes, 7 of their bits padding
    row = _row(
        Mode.DISASSEMBLE,
        image_shape=odd,
        image=compress_image(np.zeros(odd, np.uint8)),
        click=(2, 2),
        click_mask=_mask((2, 2), shape=odd),
        release_mask=bytes(2),
    )
    check_rows([row], ())
    assert _refused([replace(row, click_mask=b"\x00\x7f")]).field == "click_mask"


def test_rows_built_around_the_constructor_are_checked_too() -> None:
    """A Transition holds its mask lengths and pixels by construction; the check does not rely on it."""
    for name, value in (("click_mask", bytes(PACKED - 1)), ("release", (8, 0)), ("image_shape", (8, 8))):
        rows = _batch()
        object.__setattr__(rows[4], name, value)
        found = _refused(rows)
        assert (found.row, found.field) == (4, name), found


@pytest.mark.parametrize(
    ("image", "message"),
    [
        (compress_image(np.zeros((16, 16, 3), np.uint8)), "claims 768 bytes, (8, 8, 3) needs 192"),
        (b"junk", "not a zstd frame"),
        (compress_image(np.zeros(SHAPE, np.uint8))[:-1], "cut short"),
        (compress_image(np.zeros(SHAPE, np.uint8)) + b"\x00", "bytes after it"),
    ],
)
def test_an_image_frame_that_is_not_one_of_exactly_its_shape_is_refused(image: bytes, message: str) -> None:
    found = _refused(_with(5, image=image))
    assert (found.row, found.field) == (5, "image") and message in str(found)
    assert str(found).startswith("row 5 (transition 0/5): ")


def test_instruction_images_must_be_there_and_of_the_rows_size() -> None:
    found = _refused(_batch(), instructions=())
    assert (found.row, found.field) == (1, "instruction") and "not in the batch" in str(found)
    small = InstructionImage(0, INSTRUCTION.digest, compress_image(np.zeros((4, 4, 3), np.uint8)))
    found = _refused(_batch(), instructions=(small,))
    assert (found.row, found.field) == (1, "instruction") and "claims 48 bytes" in str(found)
    stray = InstructionImage(9, INSTRUCTION.digest, b"junk")  # no row refers to it: not looked at
    check_rows(_batch(), (INSTRUCTION, stray))


def test_the_image_shape_and_the_recolor_pair_follow_the_limits() -> None:
    found = _refused(_batch(), Limits(image_shape=(16, 16, 3)))
    assert (found.row, found.field) == (0, "image_shape")
    assert "a (8, 8, 3) image, the model reads (16, 16, 3)" in str(found)
    found = _refused(_batch(), Limits(recolor=True))
    assert (found.row, found.field) == (0, "recolor") and "has none" in str(found)
    found = _refused(_with(6, recolor=(0, 3)), Limits(colors=3))
    assert (found.row, found.field) == (6, "recolor") and "(0, 3)" in str(found)
    assert _refused(_with(6, recolor=(-1, 0))).field == "recolor"  # even where the model reads none


def test_received_values_are_quoted_short() -> None:
    found = _refused(_with(0, shape=10**60))
    assert len(str(found)) < 100 and "..." in str(found) and found.field == "shape"


def test_labels_are_the_transition_fields_and_the_heads_the_policys() -> None:
    from common.bricks.catalog import catalog
    from common.bricks.colors import COLORS
    from common.data.registry import DATASETS, generator_for
    from common.env import spaces
    from common.policy.config import PRESETS
    from common.policy.network import head_sizes
    from common.train.transitions import LABEL_FIELDS

    assert LABELS == LABEL_FIELDS and spaces.Mode is Mode
    assert NEEDS == {n: {m for m in Mode if n in spaces.MODE_KEYS[m]} for n in ("click", "release")}
    assert (spaces.NUM_ROTATIONS, spaces.NUM_TRANSLATIONS) == (
        Limits().heads["rotation"],
        Limits().heads["translation"],
    )
    assert catalog().max_class_id + 1 == SHAPES
    assert len(COLORS) <= MAX_PALETTE
    assert all(len(generator_for(name).colors) <= MAX_PALETTE for name in DATASETS)
    for config in PRESETS.values():
        assert Limits(config.num_shapes, config.num_colors).heads == head_sizes(config)
