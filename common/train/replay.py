"""The replay store: a FIFO of expert-labelled transitions, compressed, sampled uniformly.

Each transition keeps what training reads: the current image, a reference to its instruction image,
the phase, the selective-modification colours, and the expert's label (mode, parameters, and the click
and release masks of every equally correct pixel). Instruction images are stored once per episode: the
top of the stack is one of the few images pushed in that episode (or the empty stack's zeros), so each
distinct one is kept once, with a count of the transitions that refer to it, and dropped with the last.
Images are zstd-compressed (a flat-shaded 128x128 view shrinks from 48 KiB to a few KiB, at tens of
microseconds each way) and masks bit-packed, so the paper's 131K-transition store fits in memory.
"""

from __future__ import annotations

import hashlib
from collections.abc import Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np
import zstandard

from common.env.spaces import Mode
from common.expert.state import ExpertLabel

LABEL_FIELDS = ("mode", "rotation", "translation", "shape", "color", "button")
"""The discrete fields of the expert's action that a transition keeps."""


@dataclass(frozen=True, eq=False)
class _Transition:
    image: bytes
    target: bytes
    """Digest of the instruction image in its episode's table (b"" for the empty stack's zeros)."""
    episode: Hashable
    phase: int
    recolor: tuple[int, int] | None
    label: tuple[int, ...]
    click: np.ndarray
    """(row, col) of the expert's drawn click; with `release`, the teacher-forcing values."""
    release: np.ndarray
    click_mask: bytes
    release_mask: bytes
    policy_version: int


@dataclass(frozen=True, eq=False)
class Sample:
    """One transition as training reads it: an observation dict and the expert's label."""

    observation: dict[str, Any]
    label: ExpertLabel
    policy_version: int


class ReplayStore:
    """Fixed-capacity FIFO of labelled transitions with uniform sampling.

    Args:
        capacity: transitions kept; inserting beyond it evicts the oldest (the paper: 32K, 131K).
        image_shape: (H, W, 3) of the observations.
    """

    def __init__(self, capacity: int, image_shape: tuple[int, int, int] = (128, 128, 3)) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.image_shape = tuple(int(v) for v in image_shape)
        self._ring: list[_Transition | None] = [None] * self.capacity
        self._next = 0
        self._size = 0
        self.inserted = 0
        """Transitions ever added (evicted ones included)."""
        self._instructions: dict[tuple[Hashable, bytes], list[Any]] = {}
        """(episode, digest) -> [compressed image, reference count]."""
        self._compress = zstandard.ZstdCompressor(level=1).compress
        self._decompress = zstandard.ZstdDecompressor().decompress

    def __len__(self) -> int:
        return self._size

    @property
    def instruction_images(self) -> int:
        """Distinct instruction images held (each stored once per episode)."""
        return len(self._instructions)

    def add(
        self, episode: Hashable, observation: dict[str, Any], label: ExpertLabel, policy_version: int = 0
    ) -> None:
        """Store one transition: the observation it was labelled in and the expert's (valid) label."""
        if not label.valid:
            raise ValueError("only valid expert labels are training targets (the episode ends at a give-up)")
        image = np.ascontiguousarray(observation["image"], dtype=np.uint8)
        if image.shape != self.image_shape:
            raise ValueError(f"image shape {image.shape} != the store's {self.image_shape}")
        target = np.ascontiguousarray(observation["target_image"], dtype=np.uint8)
        digest = b"" if not target.any() else hashlib.blake2b(target.tobytes(), digest_size=16).digest()
        if digest:
            entry = self._instructions.get((episode, digest))
            if entry is None:
                self._instructions[(episode, digest)] = [self._compress(target.tobytes()), 1]
            else:
                entry[1] += 1
        action = label.action
        recolor = observation.get("recolor")
        item = _Transition(
            image=self._compress(image.tobytes()),
            target=digest,
            episode=episode,
            phase=int(observation["phase"]),
            recolor=None if recolor is None else (int(recolor[0]), int(recolor[1])),
            label=tuple(int(action[key]) for key in LABEL_FIELDS),
            click=np.asarray(action["click"], dtype=np.int64).copy(),
            release=np.asarray(action["release"], dtype=np.int64).copy(),
            click_mask=np.packbits(label.click_mask).tobytes(),
            release_mask=np.packbits(label.release_mask).tobytes(),
            policy_version=int(policy_version),
        )
        old = self._ring[self._next]
        if old is not None:
            self._release(old)
        self._ring[self._next] = item
        self._next = (self._next + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)
        self.inserted += 1

    def sample(self, count: int, rng: np.random.Generator) -> list[Sample]:
        """`count` transitions drawn uniformly with replacement."""
        if self._size == 0:
            raise ValueError("the replay store is empty")
        return [self._decode(self._at(int(i))) for i in rng.integers(self._size, size=count)]

    def state(self) -> dict[str, Any]:
        """Plain data (bytes, ints, lists) that `from_state` rebuilds the store from, oldest first."""
        items = [self._at(i) for i in range(self._size)]
        episodes = sorted({item.episode for item in items}, key=repr)
        if not all(isinstance(e, int) for e in episodes):
            raise TypeError("only stores keyed by integer episode ids can be saved")
        return {
            "capacity": self.capacity,
            "image_shape": list(self.image_shape),
            "inserted": self.inserted,
            "instructions": [[e, d, blob, n] for (e, d), (blob, n) in self._instructions.items()],
            "transitions": [
                [
                    t.image,
                    t.target,
                    t.episode,
                    t.phase,
                    None if t.recolor is None else list(t.recolor),
                    list(t.label),
                    t.click.tolist(),
                    t.release.tolist(),
                    t.click_mask,
                    t.release_mask,
                    t.policy_version,
                ]
                for t in items
            ],
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> ReplayStore:
        """The store that `state()` described."""
        h, w, c = state["image_shape"]
        store = cls(int(state["capacity"]), (int(h), int(w), int(c)))
        for row in state["transitions"]:
            image, target, episode, phase, recolor, label, click, release, cmask, rmask, version = row
            store._ring[store._next] = _Transition(
                image=image,
                target=target,
                episode=episode,
                phase=phase,
                recolor=None if recolor is None else (recolor[0], recolor[1]),
                label=tuple(label),
                click=np.asarray(click, dtype=np.int64),
                release=np.asarray(release, dtype=np.int64),
                click_mask=cmask,
                release_mask=rmask,
                policy_version=version,
            )
            store._next = (store._next + 1) % store.capacity
            store._size += 1
        store._instructions = {(e, d): [blob, n] for e, d, blob, n in state["instructions"]}
        store.inserted = int(state["inserted"])
        return store

    def _at(self, index: int) -> _Transition:
        """The index-th oldest transition held."""
        start = (self._next - self._size) % self.capacity
        item = self._ring[(start + index) % self.capacity]
        assert item is not None
        return item

    def _release(self, item: _Transition) -> None:
        if not item.target:
            return
        key = (item.episode, item.target)
        entry = self._instructions[key]
        entry[1] -= 1
        if entry[1] == 0:
            del self._instructions[key]

    def _decode(self, item: _Transition) -> Sample:
        h, w, _ = self.image_shape
        image = np.frombuffer(self._decompress(item.image), np.uint8).reshape(self.image_shape)
        if item.target:
            blob = self._instructions[(item.episode, item.target)][0]
            target = np.frombuffer(self._decompress(blob), np.uint8).reshape(self.image_shape)
        else:
            target = np.zeros(self.image_shape, np.uint8)
        observation: dict[str, Any] = {"image": image, "target_image": target, "phase": item.phase}
        if item.recolor is not None:
            observation["recolor"] = np.array(item.recolor, dtype=np.int64)
        action: dict[str, Any] = dict(zip(LABEL_FIELDS, item.label, strict=True))
        action["click"], action["release"] = item.click, item.release
        masks = [
            np.unpackbits(np.frombuffer(m, np.uint8), count=h * w).reshape(h, w).astype(bool)
            for m in (item.click_mask, item.release_mask)
        ]
        label = ExpertLabel(True, Mode(item.label[0]).name.lower(), action, masks[0], masks[1])
        return Sample(observation, label, item.policy_version)
