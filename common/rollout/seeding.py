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
    return _map_ints(rng.bit_generator.state, str)


def set_generator_state(rng: np.random.Generator, state: dict[str, Any]) -> None:
    """Put a generator back into a state `generator_state` took."""
    rng.bit_generator.state = _map_ints(state, int, strings=True)


def _map_ints(value: Any, convert: Any, strings: bool = False) -> Any:
    if isinstance(value, dict):
        return {k: v if k == "bit_generator" else _map_ints(v, convert, strings) for k, v in value.items()}
    if isinstance(value, int) and not strings:
        return convert(value)
    if isinstance(value, str) and strings:
        return convert(value)
    return value
