"""The learner's config: `instructionet learner` parses to it, `services.learner.main.run` runs it."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from services.config import (
    DEFAULT_PRESET,
    DEVICES,
    REPLAY_SHARDS,
    BusConfig,
    ServiceConfig,
    flag,
    from_namespace,
    key_chunk,
)

LOG = "log.jsonl"
"""The learner's folder's log: one JSON line per publication (its learning curve)."""


@dataclass(frozen=True, kw_only=True)
class LearnerConfig:
    """One learner process.

    Attributes:
        bus: its bus.
        folder: the checkpoint's folder (`--dir`; a restart resumes it).
        preset: the training preset (common/train/config.py).
        device: "auto" (CUDA if there is one), "cpu" or "cuda".
        publish_every: train steps between weight versions.
        checkpoint_every: train steps between checkpoints.
        batch_size: transitions per step (None: the preset's).
        name: this instance's name.
        threads: torch CPU threads (more oversubscribe shared cores; raise it on a box of its own).
        compile: compile the training forward with `torch.compile` (`LearnerCore`'s flag, docs/gpu.md).
        replay_shards: the run's replay shards; each step asks every one for its share of the batch.
        service: status lines and /metrics.
    """

    command: ClassVar[str] = "learner"

    bus: BusConfig
    folder: Path = field(metadata=flag("--dir"))
    preset: str = DEFAULT_PRESET
    device: str = DEVICES[0]
    publish_every: int = 50
    checkpoint_every: int = 200
    batch_size: int | None = None
    name: str = "learner"
    threads: int = 1
    compile: bool = False
    replay_shards: int = REPLAY_SHARDS
    service: ServiceConfig = ServiceConfig(metrics_port=9103)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> LearnerConfig:
        """The config `instructionet learner` was given; InstructioNetError naming a bad value."""
        from common.train.config import train_preset

        service = ServiceConfig.from_args(args)
        key_chunk("--name", "instance", args.name)
        train_preset(args.preset)  # an unknown preset is an error before anything connects
        return from_namespace(cls, args, bus=BusConfig.from_args(args), service=service)
