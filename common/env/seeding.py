"""The one seeding rule of an episode: the env reset seed and the generator of every choice made in it."""

from __future__ import annotations

from typing import Any

import numpy as np

_CHOICES = 0x5EED
"""Second word of the choice generator's seed, so it never equals a generator seeded by `seed` alone."""


def episode_rng(seed: int) -> np.random.Generator:
    """The generator of an episode reset with `seed`: expert draws, policy sampling and mixture coins.

    An episode is reproduced by resetting the env with the same seed (and scene index) and drawing
    from this generator in the same order, whoever runs it (rollouts, the labelling wrapper, actors).
    """
    return np.random.default_rng([int(seed), _CHOICES])


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    """The generator's state as plain data that msgpack and JSON carry (its 128-bit words as strings)."""
    return _convert(rng.bit_generator.state, int, str)


def set_generator_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    """Put a generator back into a state `generator_state` took."""
    rng.bit_generator.state = _convert(state, str, int)


def _convert(value: Any, kind: type, to: type) -> Any:
    """`value` with every `kind` leaf (the generator's name excepted) passed through `to`."""
    if isinstance(value, dict):
        return {k: v if k == "bit_generator" else _convert(v, kind, to) for k, v in value.items()}
    return to(value) if isinstance(value, kind) else value
