"""What `instructionet up` starts: one command line per service, its log file and metrics port (pure)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from common.train.config import train_preset

HOST = "127.0.0.1"


@dataclass(frozen=True)
class UpConfig:
    """The embedded default on one machine.

    Attributes:
        preset: the training preset (common/train/config.py) every service reads.
        actors: actor processes.
        out: the run directory: logs/, replay/, learner/, eval/, ports.json.
        run: the bus key prefix.
        router_port: where the router listens on 127.0.0.1.
        metrics_base: replay's metrics port; the learner, evaluator and actors take the next ones.
        envs: env copies per actor (default: the preset's).
        alpha: the expert's share of acting (default: the preset's).
        samples_per_insert: the replay's rate limit (default: the preset's; 0 turns it off).
        min_size: transitions in the replay before the learner's first sample.
        publish_every: learner steps between weight versions.
        eval_every: versions between evaluations.
        eval_episodes: test episodes per evaluation.
        device: the learner's device ("auto": CUDA when there is one).
        seed: actor i acts with seed `seed + i`.
        extra: more arguments per service name ("learner", "actor", ...), for experiments.
    """

    preset: str = "rc2-cpu"
    actors: int = 1
    out: Path = Path("runs/up")
    run: str = "up"
    router_port: int = 7447
    metrics_base: int = 9102
    envs: int | None = None
    alpha: float | None = None
    samples_per_insert: float | None = None
    min_size: int = 1024
    publish_every: int = 50
    eval_every: int = 1
    eval_episodes: int = 5
    device: str = "auto"
    seed: int = 0
    extra: dict[str, list[str]] = field(default_factory=dict)


@dataclass(frozen=True)
class Process:
    """One service to start: its name, `instructionet` arguments, log file and metrics port (0: none)."""

    name: str
    args: list[str]
    log: Path
    metrics_port: int

    @property
    def metrics_url(self) -> str | None:
        """Where its /metrics is served, if anywhere."""
        return f"http://{HOST}:{self.metrics_port}/metrics" if self.metrics_port else None


def plan(config: UpConfig) -> list[Process]:
    """The router first, then the replay, the learner, the evaluator and the actors, in start order.

    The replay's rate limit follows the preset unless overridden; its tolerance covers a few batches
    of both sides, so neither stalls on every call.
    """
    preset = train_preset(config.preset)  # an unknown preset fails here, before anything starts
    if config.actors < 1:
        raise ValueError(f"need at least one actor, got {config.actors}")
    out, logs = config.out, config.out / "logs"
    endpoint = f"tcp/{HOST}:{config.router_port}"
    bus = ["--connect", endpoint, "--run", config.run]
    ratio = preset.samples_per_insert if config.samples_per_insert is None else config.samples_per_insert
    actor_batch = 64
    replay = [
        "replay", *bus, "--dir", str(out / "replay"), "--capacity", str(preset.replay_size),
        "--min-size", str(config.min_size), "--status-every", "10",
    ]  # fmt: skip
    if ratio > 0:
        tolerance = math.ceil(4 * max(ratio * actor_batch, preset.batch_size))
        replay += ["--samples-per-insert", f"{ratio:g}", "--tolerance", str(tolerance)]
    learner = [
        "learner", *bus, "--preset", config.preset, "--dir", str(out / "learner"),
        "--device", config.device, "--publish-every", str(config.publish_every), "--status-every", "10",
    ]  # fmt: skip
    evaluator = [
        "evaluator", *bus, "--preset", config.preset, "--dir", str(out / "eval"),
        "--episodes", str(config.eval_episodes), "--every", str(config.eval_every), "--status-every", "10",
        "--threads", "1",
    ]  # fmt: skip
    port = iter(range(config.metrics_base, config.metrics_base + 3 + config.actors))
    found = [
        Process("router", ["router", "--listen", endpoint], logs / "router.log", 0),
        Process("replay", replay, logs / "replay.log", next(port)),
        Process("learner", learner, logs / "learner.log", next(port)),
        Process("evaluator", evaluator, logs / "evaluator.log", next(port)),
    ]
    for i in range(config.actors):
        args = [
            "actor", *bus, "--preset", config.preset, "--name", f"actor{i}", "--seed", str(config.seed + i),
            "--batch-size", str(actor_batch), "--status-every", "10",
        ]  # fmt: skip
        if config.envs is not None:
            args += ["--envs", str(config.envs)]
        if config.alpha is not None:
            args += ["--alpha", f"{config.alpha:g}"]
        found.append(Process(f"actor{i}", args, logs / f"actor{i}.log", next(port)))
    return [
        Process(
            p.name,
            [
                *p.args,
                *(["--metrics-port", str(p.metrics_port)] if p.metrics_port else []),
                *config.extra.get(p.name.rstrip("0123456789"), []),
            ],
            p.log,
            p.metrics_port,
        )  # fmt: skip
        for p in found
    ]
