"""The replay store: a FIFO of expert-labelled transitions in their wire form, sampled by mode weight.

One store serves the one-process trainer and the replay service, and imports nothing of the simulator
(the replay service's process stays free of it). It holds `common.wire` records:
each Transition keeps the zstd-compressed image, the phase, the selective-modification colours, the
expert's label with bit-packed masks, and a digest naming its instruction image. Instruction images
are stored once per episode: the top of the stack is one of the few images pushed in that episode (or
the empty stack's zeros), so each distinct one is kept once, with a count of the transitions that
refer to it, and dropped with the last. A flat-shaded 128x128 view compresses from 48 KiB to a few
KiB, so the paper's 131K-transition store fits in memory.

Sampling is uniform (the paper's) unless the store is given weights by the expert's mode: then a
transition is drawn with probability proportional to its mode's weight, so the rows that train a head
read on few rows (colour on INSERT, the release on ASSEMBLE) come more often.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping
from typing import Any

import numpy as np

from common.wire.codec import decode, encode
from common.wire.messages import InstructionImage, SampleBatch, Transition

_Key = tuple[Hashable, int, bytes]
"""(source, episode id, digest) of an instruction image: episode ids are unique per source (actor)."""


class ReplayStore:
    """Fixed-capacity FIFO of labelled transitions, sampled uniformly or by the weight of their mode.

    Args:
        capacity: transitions kept; inserting beyond it evicts the oldest (the paper: 32K, 131K).
        mode_weights: the sampling weight of a transition by its label's mode (`Mode` value; a mode
            not named: 1). None or all ones: uniform, the paper's.
    """

    def __init__(self, capacity: int, mode_weights: Mapping[int, float] | None = None) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        weights = {int(mode): float(w) for mode, w in (mode_weights or {}).items() if w != 1}
        if not all(w > 0 and np.isfinite(w) for w in weights.values()):
            raise ValueError(f"mode weights must be finite and > 0, got {mode_weights!r}")
        self.capacity = int(capacity)
        self.mode_weights = weights
        """Each mode's sampling weight that is not 1 (empty: uniform sampling)."""
        # Ring slot i's weight.
        self._weight = np.ones(self.capacity) if weights else None
        self._cdf: np.ndarray | None = None
        self._ring: list[tuple[Hashable, Transition] | None] = [None] * self.capacity
        self._next = 0
        self._size = 0
        self.inserted = 0
        """Transitions ever added (evicted ones included)."""
        self._instructions: dict[_Key, list[Any]] = {}
        """(source, episode, digest) -> [InstructionImage, reference count]."""

    def __len__(self) -> int:
        return self._size

    @property
    def instruction_images(self) -> int:
        """Distinct instruction images held (each stored once per episode)."""
        return len(self._instructions)

    def insert(
        self, transition: Transition, instruction: InstructionImage | None, source: Hashable = ""
    ) -> None:
        """Store one wire transition and (once per episode) its instruction image.

        Raises:
            ValueError: the transition names an instruction image that neither comes with it nor is held.
        """
        if transition.instruction:
            key = (source, transition.episode_id, transition.instruction)
            entry = self._instructions.get(key)
            if entry is None:
                if instruction is None or instruction.digest != transition.instruction:
                    raise ValueError(
                        f"transition {transition.episode_id}/{transition.index} names an instruction image "
                        "that was never sent"
                    )
                self._instructions[key] = [instruction, 1]
            else:
                entry[1] += 1
        old = self._ring[self._next]
        if old is not None:
            self._release(*old)
        self._put(source, transition)
        self.inserted += 1

    def sample(self, count: int, rng: np.random.Generator) -> SampleBatch:
        """`count` transitions drawn with replacement, with the instruction images they need.

        Uniformly, or with probability proportional to their mode's weight (`mode_weights`).
        """
        if self._size == 0:
            raise ValueError("the replay store is empty")
        drawn = [self._pick(int(i)) for i in self._slots(count, rng)]
        images: dict[tuple[int, bytes], InstructionImage] = {}
        for source, t in drawn:
            if t.instruction:
                image = self._instructions[(source, t.episode_id, t.instruction)][0]
                # Digests are of the content, so two actors' equal (episode, digest) are the same image.
                images.setdefault((t.episode_id, t.instruction), image)
        return SampleBatch(tuple(t for _, t in drawn), tuple(images.values()), self._size, self.inserted)

    def state(self) -> dict[str, Any]:
        """Plain data (bytes, ints, lists) that `from_state` rebuilds the store from, oldest first."""
        items = [self._at(i) for i in range(self._size)]
        if not all(isinstance(source, (str, int)) for source, _ in items):
            raise TypeError("only stores whose sources are strings or integers can be saved")
        return {
            "capacity": self.capacity,
            "inserted": self.inserted,
            "instructions": [
                [s, e, encode(image), n] for (s, e, _), (image, n) in self._instructions.items()
            ],
            "transitions": [[source, encode(t)] for source, t in items],
        }

    @classmethod
    def from_state(
        cls, state: dict[str, Any], mode_weights: Mapping[int, float] | None = None
    ) -> ReplayStore:
        """The store that `state()` described, sampled with `mode_weights` (the constructor's)."""
        store = cls(int(state["capacity"]), mode_weights)
        for source, blob in state["transitions"]:
            store._put(source, decode(blob, Transition))
        for source, episode, blob, count in state["instructions"]:
            image = decode(blob, InstructionImage)
            store._instructions[(source, episode, image.digest)] = [image, count]
        store.inserted = int(state["inserted"])
        return store

    def _put(self, source: Hashable, transition: Transition) -> None:
        """Write the next ring slot (its old occupant already released) and advance."""
        self._ring[self._next] = (source, transition)
        if self._weight is not None:
            self._weight[self._next] = self.mode_weights.get(transition.mode, 1.0)
            self._cdf = None
        self._next = (self._next + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def _slots(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """`count` ring slots drawn with replacement: uniformly, or by weight.

        Either way an index into the held transitions oldest first is drawn and mapped to its slot, so a
        store rebuilt by `from_state` (whose slots start at 0) draws what the saved one would have.
        """
        start = (self._next - self._size) % self.capacity
        if self._weight is None:
            # The draws of the paper's uniform sampler (and of every run before weights existed).
            return (start + rng.integers(self._size, size=count)) % self.capacity
        if self._cdf is None:  # once per sample after inserts, O(size); the filled slots are 0 .. size-1
            self._cdf = np.cumsum(np.roll(self._weight[: self._size], -start))
        drawn = np.searchsorted(self._cdf, rng.random(count) * self._cdf[-1], side="right")
        # A draw of exactly the total (rounding) stays in range.
        return (start + np.minimum(drawn, self._size - 1)) % self.capacity

    def _pick(self, slot: int) -> tuple[Hashable, Transition]:
        """The transition in a filled ring slot, with its source."""
        item = self._ring[slot]
        assert item is not None
        return item

    def _at(self, index: int) -> tuple[Hashable, Transition]:
        """The index-th oldest transition held, with its source."""
        return self._pick((self._next - self._size + index) % self.capacity)

    def _release(self, source: Hashable, transition: Transition) -> None:
        if not transition.instruction:
            return
        key = (source, transition.episode_id, transition.instruction)
        entry = self._instructions[key]
        entry[1] -= 1
        if entry[1] == 0:
            del self._instructions[key]
