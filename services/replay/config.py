"""The replay's config: `instructionet replay` parses to it, `services.replay.main.run` runs it."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from services.config import BusConfig, ServiceConfig, flag, from_namespace

MAX_SAMPLE = 4096
"""The most transitions one SampleRequest may ask for: a request is a promise of memory (the paper's
batch is 64; a count of 300,000 once took a replay to 3 GB before anything refused it)."""


@dataclass(frozen=True, kw_only=True)
class ReplayConfig:
    """One replay process.

    Attributes:
        bus: its bus.
        folder: the data folder (`--dir`: the journal; a restart resumes it).
        capacity: transitions kept.
        samples_per_insert: the rate limit (None: none).
        min_size: transitions before the first sample (with a rate limit).
        tolerance: samples either side may run ahead (with a rate limit).
        max_sample: the most transitions one sample request may ask for; more is refused.
        name: this instance's name.
        shard: this replay's shard of a sharded run (0 .. shards - 1; None: the run's only replay).
        service: status lines and /metrics.
    """

    command: ClassVar[str] = "replay"

    bus: BusConfig
    folder: Path = field(metadata=flag("--dir"))
    capacity: int = 32768
    samples_per_insert: float | None = None
    min_size: int = 1024
    tolerance: int = 256
    max_sample: int = MAX_SAMPLE
    name: str = "replay"
    shard: int | None = None
    service: ServiceConfig = ServiceConfig(metrics_port=9102)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ReplayConfig:
        """The config `instructionet replay` was given; InstructioNetError naming a bad value."""
        from common.errors import InstructioNetError

        service = ServiceConfig.from_args(args)
        if args.samples_per_insert is not None and not args.samples_per_insert > 0:
            raise InstructioNetError(f"--samples-per-insert must be > 0, got {args.samples_per_insert}")
        return from_namespace(cls, args, bus=BusConfig.from_args(args), service=service)
