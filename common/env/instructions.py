"""The instruction stack: images (and their assemblies) pushed during the break phase, popped in make."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.scene.assembly import Assembly


@dataclass(frozen=True, eq=False)
class Instruction:
    """One stack entry: what the scene looked like, and what it was, when it was pushed."""

    image: np.ndarray
    assembly: Assembly


class InstructionStack:
    """A plain, unbounded stack; the policy only ever sees the top image.

    Unlike LTRON's step counter over a list, a push always records the current scene, and a pop
    always discards the top, so the stack means exactly what the paper says.
    """

    def __init__(self) -> None:
        self._items: list[Instruction] = []

    def __len__(self) -> int:
        return len(self._items)

    def push(self, image: np.ndarray, assembly: Assembly) -> None:
        """Record the current image and assembly on top."""
        self._items.append(Instruction(image.copy(), assembly))

    def pop(self) -> bool:
        """Discard the top entry; False when the stack is empty."""
        if not self._items:
            return False
        self._items.pop()
        return True

    @property
    def top(self) -> Instruction | None:
        """The top entry, or None when empty."""
        return self._items[-1] if self._items else None

    def assemblies(self) -> list[Assembly]:
        """Every entry's assembly, bottom first (the expert's Ā)."""
        return [item.assembly for item in self._items]

    def clear(self) -> None:
        """Drop every entry."""
        self._items.clear()
