"""The one seeding rule of an episode: the env reset seed and the generator of every choice made in it."""

from __future__ import annotations

import numpy as np

_CHOICES = 0x5EED
"""Second word of the choice generator's seed, so it never equals a generator seeded by `seed` alone."""


def episode_rng(seed: int) -> np.random.Generator:
    """The generator of an episode reset with `seed`: expert draws, policy sampling and mixture coins.

    An episode is reproduced by resetting the env with the same seed (and scene index) and drawing
    from this generator in the same order, whoever runs it (rollouts, the labelling wrapper, actors).
    """
    return np.random.default_rng([int(seed), _CHOICES])
