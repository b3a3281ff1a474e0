"""The replay's config: `instructionet replay` parses to it, `services.replay.main.run` runs it."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from common.wire.labels import Mode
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
        mode_weights: sampling weight by the label's lower-case mode name (`--mode-weights
            insert=2,...`; a mode not named: 1; empty: uniform). `instructionet up` passes the
            preset's `replay_mode_weights`.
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
    mode_weights: dict[str, float] = field(default_factory=dict)
    service: ServiceConfig = ServiceConfig(metrics_port=9102)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ReplayConfig:
        """The config `instructionet replay` was given; InstructioNetError naming a bad value."""
        from common.errors import InstructioNetError

        service = ServiceConfig.from_args(args)
        if args.samples_per_insert is not None and not args.samples_per_insert > 0:
            raise InstructioNetError(f"--samples-per-insert must be > 0, got {args.samples_per_insert}")
        return from_namespace(cls, args, bus=BusConfig.from_args(args), service=service)


def parse_mode_weights(text: str) -> dict[str, float]:
    """`insert=2,assemble=3` as {"insert": 2.0, "assemble": 3.0}; argparse's error naming a bad part."""
    weights: dict[str, float] = {}
    names = ", ".join(mode.name.lower() for mode in Mode)
    for part in filter(None, (p.strip() for p in text.split(","))):
        name, sep, value = (item.strip() for item in part.partition("="))
        if not sep or name.upper() not in Mode.__members__:
            raise argparse.ArgumentTypeError(f"{part!r} is not MODE=WEIGHT with a mode of {names}")
        try:
            weight = float(value)
        except ValueError:
            weight = float("nan")
        if not 0 < weight < float("inf"):
            raise argparse.ArgumentTypeError(
                f"the weight of {name} must be a finite number > 0, got {value!r}"
            )
        weights[name.lower()] = weight
    return weights
