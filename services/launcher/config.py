"""The config of `instructionet up`: the embedded default on one machine (its defaults are the services')."""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from services.config import DEFAULT_PRESET, flag, from_namespace, run_name
from services.evaluator.config import EvaluatorConfig
from services.learner.config import LearnerConfig
from services.replay.config import ReplayConfig


@dataclass(frozen=True)
class UpConfig:
    """The embedded default on one machine.

    Attributes:
        preset: the training preset (common/train/config.py) every service reads.
        actors: actor processes.
        out: the run directory: logs/, replay/, learner/, eval/, ports.json.
        run: the bus key prefix.
        router_port: where the router listens on 127.0.0.1.
        metrics_base: replay's metrics port; the learner, evaluator and actors take the next ones (by
            default the services' own defaults, in that order).
        envs: env copies per actor (default: the preset's).
        alpha: the expert's share of acting (default: the preset's).
        samples_per_insert: the replay's rate limit (default: the preset's; 0 turns it off).
        min_size: transitions in the replay before the learner's first sample.
        publish_every: learner steps between weight versions.
        eval_every: versions between evaluations.
        eval_episodes: test episodes per evaluation.
        device: the learner's device ("auto": CUDA when there is one).
        seed: actor i acts with seed `seed + i`.
        replay_shards: replay processes (1: one replay, on the unsharded keys; N: replay0 .. replayN-1,
            each actor sending to one, the learner asking all; docs/services.md "Replay shards").
        learn: start the learner and the evaluator (False: the router, the replay and the actors
            only, for measuring them alone: `bench.pipeline --learner none`).
        extra: config fields to replace per service ("learner", "actor", ...), for experiments, e.g.
            `{"actor": {"mixture": "episode"}}`.
    """

    preset: str = DEFAULT_PRESET
    actors: int = 1
    out: Path = Path("runs/up")
    run: str = "up"
    router_port: int = 7447
    metrics_base: int = ReplayConfig.service.metrics_port
    envs: int | None = None
    alpha: float | None = None
    samples_per_insert: float | None = None
    min_size: int = ReplayConfig.min_size
    publish_every: int = LearnerConfig.publish_every
    eval_every: int = EvaluatorConfig.every
    eval_episodes: int = EvaluatorConfig.episodes
    device: str = LearnerConfig.device
    seed: int = 0
    replay_shards: int = LearnerConfig.replay_shards
    learn: bool = field(default=True, metadata=flag("--no-learner"))
    extra: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> UpConfig:
        """The config `instructionet up` was given (--out: runs/<run>); InstructioNetError for a bad --run."""
        name = run_name(args)
        return from_namespace(cls, args, out=args.out or Path("runs") / name, run=name, extra={})
