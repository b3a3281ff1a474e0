"""What a Transition's labels mean: the action modes, the keys each one reads, and the head sizes.

They live on the wire's floor so that a process that only moves bytes (the replay) can tell a label
that can be trained on from one that cannot, without the simulator (`common.wire.validate`).
`common.env.spaces` re-exports `Mode` and `MODE_KEYS`; its action space has exactly these sizes,
counted there from the simulator's own tables (tests/common/wire/test_validate.py checks that they
agree).
"""

from __future__ import annotations

from collections.abc import Mapping
from enum import IntEnum


class Mode(IntEnum):
    """Action primitives (paper section 3.1 plus the instruction stack)."""

    ROTATE = 0
    TRANSLATE = 1
    INSERT = 2
    ASSEMBLE = 3
    DISASSEMBLE = 4
    PUSH = 5
    POP = 6
    PHASE = 7
    DONE = 8


def by_mode(named: Mapping[str, float]) -> dict[int, float]:
    """Values by lower-case mode name ({"insert": 2.0}) as values by `Mode` value ({2: 2.0}).

    Raises:
        ValueError: a name that is not a mode's.
    """
    unknown = sorted(
        repr(name)
        for name in named
        if not isinstance(name, str) or name.upper() not in Mode.__members__ or name != name.lower()
    )
    if unknown:
        raise ValueError(f"not modes: {unknown}; modes: {', '.join(m.name.lower() for m in Mode)}")
    return {int(Mode[name.upper()]): float(value) for name, value in named.items()}


MODE_KEYS: dict[Mode, tuple[str, ...]] = {
    Mode.ROTATE: ("button", "click", "rotation"),
    Mode.TRANSLATE: ("button", "click", "translation"),
    Mode.INSERT: ("shape", "color"),
    Mode.ASSEMBLE: ("button", "click", "release"),
    Mode.DISASSEMBLE: ("button", "click"),
    Mode.PUSH: (),
    Mode.POP: (),
    Mode.PHASE: (),
    Mode.DONE: (),
}
"""The keys each mode reads besides `mode` (validated strictly); the other keys are ignored."""

ROTATIONS = 24
"""Rotation head: the cube's 24 orthogonal rotations (`common.bricks.rotations.ORTHOGONAL_ROTATIONS`)."""

TRANSLATIONS = 30
"""Translation head: 3 axes x 2 signs x 5 distances (`common.scene.edits.TRANSLATE_DISTANCES`)."""

BUTTONS = 2
"""Button head: 1 clicks the stud map and releases on the anti-stud map, 0 the reverse."""

SHAPES = 69
"""Shape head size: class ids 0..68 (the env's action space, the catalog's largest class id + 1; 0 means
none)."""

MAX_PALETTE = 64
"""The most colours a palette may hold, so the widest colour head (and recolor index) there is: a
palette is a set of the colour table's LDraw colours (43 of them). A run's head is its dataset's
palette (RC: 6)."""
