"""What `instructionet up` starts: one service config per process, its log file and metrics port (pure)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TypeVar

from common.train.config import train_preset
from common.wire.signing import TRUSTED_FILE
from common.wire.topics import MAX_SHARDS
from services.actor.config import ActorConfig
from services.config import BusConfig, ServiceConfig
from services.evaluator.config import EvaluatorConfig
from services.launcher.config import UpConfig
from services.learner.config import LearnerConfig
from services.replay.config import ReplayConfig
from services.router.config import RouterConfig

__all__ = ["HOST", "Process", "ServiceConfigs", "UpConfig", "plan"]

HOST = "127.0.0.1"

KEYS = "keys"
"""The run folder's keys: a signing key per process (NAME.key, 0600) and the run's trusted.json."""

ServiceConfigs = RouterConfig | ReplayConfig | LearnerConfig | EvaluatorConfig | ActorConfig
"""What one planned process runs (`services.config.to_argv` gives its command line)."""

_S = TypeVar("_S", RouterConfig, ReplayConfig, LearnerConfig, EvaluatorConfig, ActorConfig)


@dataclass(frozen=True)
class Process:
    """One service to start: its name, config and log file."""

    name: str
    config: ServiceConfigs
    log: Path

    @property
    def role(self) -> str:
        """The service it runs: its command (actor0 and actor1 are both "actor")."""
        return self.config.command

    @property
    def metrics_port(self) -> int:
        """Where it serves /metrics (0: nowhere; the router has none)."""
        return 0 if isinstance(self.config, RouterConfig) else self.config.service.metrics_port

    @property
    def metrics_url(self) -> str | None:
        """Where its /metrics is served, if anywhere."""
        return f"http://{HOST}:{self.metrics_port}/metrics" if self.metrics_port else None


def plan(config: UpConfig) -> list[Process]:
    """The router first, then the replay (or its shards), the learner, the evaluator and the actors.

    Every service gets the services' defaults but for its bus (the router on 127.0.0.1, its own
    signing key and the run's trusted keys in `out/keys`, which the launcher makes), its folder
    under `out`, its metrics port (consecutive from `metrics_base`) and what `config` sets; then the
    fields `config.extra` replaces. The replay's rate limit follows the preset unless overridden; its
    tolerance covers a few batches of both sides, so neither stalls on every call.
    """
    preset = train_preset(config.preset)  # an unknown preset fails here, before anything starts
    if config.actors < 1:
        raise ValueError(f"need at least one actor, got {config.actors}")
    if not 1 <= config.replay_shards <= MAX_SHARDS:
        raise ValueError(f"replay shards must be in 1..{MAX_SHARDS}, got {config.replay_shards}")
    out, logs = config.out, config.out / "logs"
    endpoint = f"tcp/{HOST}:{config.router_port}"
    keys = out / KEYS

    def bus(name: str) -> BusConfig:  # each process signs with its own key and trusts the run's keys
        return BusConfig(
            connect=(endpoint,),
            run=config.run,
            signing_key=keys / f"{name}.key",
            trusted_keys=keys / TRUSTED_FILE,
        )

    def service(index: int) -> ServiceConfig:
        # replay (shard 0) 0, learner 1, evaluator 2, actor i 3 + i, then replay shards 1, 2, ...
        return ServiceConfig(metrics_port=config.metrics_base + index)

    def extra(role: str, service_config: _S) -> _S:
        return replace(service_config, **config.extra.get(role, {}))

    actors = [
        extra(
            "actor",
            ActorConfig(
                bus=bus(f"actor{i}"),
                preset=config.preset,
                envs=config.envs,
                alpha=config.alpha,
                name=f"actor{i}",
                seed=config.seed + i,
                replay_shards=config.replay_shards,
                service=service(3 + i),
            ),
        )
        for i in range(config.actors)
    ]
    ratio = preset.samples_per_insert if config.samples_per_insert is None else config.samples_per_insert
    actor_batch = max(actor.batch_size for actor in actors)
    replay = ReplayConfig(
        bus=bus("replay"),
        folder=out / "replay",
        capacity=preset.replay_size // config.replay_shards,
        samples_per_insert=ratio if ratio > 0 else None,
        min_size=config.min_size,
        mode_weights=preset.replay_mode_weights,
        tolerance=math.ceil(4 * max(ratio * actor_batch, preset.batch_size))
        if ratio > 0
        else ReplayConfig.tolerance,
        service=service(0),
    )
    replays = [("replay", replay)]
    if config.replay_shards > 1:  # each its own name, key, journal and port; the capacity split
        replays = [
            (
                f"replay{k}",
                replace(
                    replay,
                    bus=bus(f"replay{k}"),
                    folder=out / "replay" / str(k),
                    name=f"replay{k}",
                    shard=k,
                    service=service(0 if k == 0 else 2 + config.actors + k),
                ),
            )
            for k in range(config.replay_shards)
        ]
    learner = LearnerConfig(
        bus=bus("learner"),
        folder=out / "learner",
        preset=config.preset,
        device=config.device,
        publish_every=config.publish_every,
        replay_shards=config.replay_shards,
        service=service(1),
    )
    evaluator = EvaluatorConfig(
        bus=bus("evaluator"),
        folder=out / "eval",
        preset=config.preset,
        episodes=config.eval_episodes,
        every=config.eval_every,
        service=service(2),
    )
    return [
        Process("router", extra("router", RouterConfig(listen=(endpoint,))), logs / "router.log"),
        *(Process(name, extra("replay", shard), logs / f"{name}.log") for name, shard in replays),
        *(
            [
                Process("learner", extra("learner", learner), logs / "learner.log"),
                Process("evaluator", extra("evaluator", evaluator), logs / "evaluator.log"),
            ]
            if config.learn
            else []
        ),
        *(Process(actor.name, actor, logs / f"{actor.name}.log") for actor in actors),
    ]
