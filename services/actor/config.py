"""The actor's config: `instructionet actor` parses to it, `services.actor.main.run` runs it."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import ClassVar

from services.config import (
    DEFAULT_PRESET,
    REPLAY_SHARDS,
    BusConfig,
    ServiceConfig,
    from_namespace,
    key_chunk,
)

MIXTURES = ("step", "episode")
"""--mixture: one coin per action (the paper) or one per episode of each env."""


@dataclass(frozen=True, kw_only=True)
class ActorConfig:
    """One actor process.

    Attributes:
        bus: its bus.
        preset: the training preset: dataset, env options, the default envs and alpha.
        envs: env copies (None: the preset's).
        alpha: the expert's share of acting (None: the preset's).
        mixture: "step" (a coin per action) or "episode" (a coin per episode of each env).
        batch_size: transitions per message.
        max_pending: unacknowledged batches before the actor waits (services.actor.outbox.MAX_PENDING:
            keeps the data fresh when the replay paces inserts to the learner).
        name: this actor's name (its run id adds a random suffix).
        seed: the episode seed (None: a random one at start).
        device: where the policy runs (cpu or cuda).
        threads: torch threads.
        replay_shards: the run's replay shards; the actor sends to the one its run id hashes to
            (`topics.shard_of`; 1: the run's only replay).
        service: status lines and /metrics.
    """

    command: ClassVar[str] = "actor"

    bus: BusConfig
    preset: str = DEFAULT_PRESET
    envs: int | None = None
    alpha: float | None = None
    mixture: str = MIXTURES[0]
    batch_size: int = 64
    max_pending: int = 8
    name: str = "actor"
    seed: int | None = None
    device: str = "cpu"
    threads: int = 1
    replay_shards: int = REPLAY_SHARDS
    service: ServiceConfig = ServiceConfig(metrics_port=9105)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ActorConfig:
        """The config `instructionet actor` was given; InstructioNetError naming a bad value."""
        from common.errors import InstructioNetError
        from common.train.config import train_preset

        service = ServiceConfig.from_args(args)
        preset = train_preset(args.preset)
        alpha = preset.alpha if args.alpha is None else args.alpha
        if not 0.0 <= alpha <= 1.0:
            raise InstructioNetError(f"--alpha must be in [0, 1], got {alpha}")
        key_chunk("--name", "actor", args.name)
        return from_namespace(cls, args, bus=BusConfig.from_args(args), service=service)
