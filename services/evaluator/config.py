"""The evaluator's config: `instructionet evaluator` parses to it, `services.evaluator.main.run` runs it."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar

from services.config import DEFAULT_PRESET, DEVICES, BusConfig, ServiceConfig, flag, from_namespace, key_chunk

if TYPE_CHECKING:
    from common.train.config import TrainConfig


@dataclass(frozen=True, kw_only=True)
class EvaluatorConfig:
    """One evaluator process.

    Attributes:
        bus: its bus.
        folder: where results.csv and mcap/ go (`--dir`).
        preset: the training preset: dataset and env options.
        episodes: test episodes per evaluation: few, so that `instructionet up` on a CPU evaluates
            often; the paper's table uses more (the preset's eval_episodes, `instructionet eval`).
        every: evaluate every V-th policy version.
        dataset: evaluate on this dataset (None: the preset's).
        sample: sample every head, as the paper evaluates (`--argmax` turns it off).
        labels: the expert labels every state it sees in the MCAP logs (`--no-labels` turns it off).
        device: "auto" (CUDA if there is one), "cpu" or "cuda".
        threads: torch threads (on shared CPU cores more threads were measured slower).
        name: this instance's name.
        service: status lines and /metrics.
    """

    command: ClassVar[str] = "evaluator"

    bus: BusConfig
    folder: Path = field(metadata=flag("--dir"))
    preset: str = DEFAULT_PRESET
    episodes: int = 5
    every: int = 1
    dataset: str | None = None
    sample: bool = field(default=True, metadata=flag("--argmax"))
    labels: bool = field(default=True, metadata=flag("--no-labels"))
    device: str = DEVICES[0]
    threads: int = 1
    name: str = "evaluator"
    service: ServiceConfig = ServiceConfig(metrics_port=9104)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> EvaluatorConfig:
        """The config `instructionet evaluator` was given; InstructioNetError naming a bad value."""
        from common.data.registry import DATASETS
        from common.errors import InstructioNetError
        from common.train.config import train_preset

        service = ServiceConfig.from_args(args)
        train_preset(args.preset)
        if args.dataset is not None and args.dataset not in DATASETS:
            raise InstructioNetError(
                f"--dataset: unknown dataset {args.dataset!r}; known: {', '.join(DATASETS)}"
            )
        key_chunk("--name", "evaluator", args.name)
        bus = BusConfig.from_args(args)
        resolve_device(args.device)  # cuda without a device is an error before anything connects
        return from_namespace(cls, args, bus=bus, service=service)

    def train_config(self) -> TrainConfig:
        """The preset, on `dataset` where one is given."""
        from common.train.config import train_preset

        if self.dataset is None:
            return train_preset(self.preset)
        return train_preset(self.preset, dataset=self.dataset)


def resolve_device(choice: str) -> str:
    """The device --device names: "auto" is CUDA when there is one; InstructioNetError for a missing CUDA."""
    import torch

    from common.errors import InstructioNetError

    if choice == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if choice == "cuda" and not torch.cuda.is_available():
        raise InstructioNetError("--device cuda: no CUDA device is available (use --device cpu)")
    return choice
