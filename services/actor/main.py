"""`instructionet actor`: K envs and the expert acting with the newest weights, until Ctrl-C or SIGTERM."""

from __future__ import annotations

import secrets
import time
import uuid

import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.pool import EnvPool
from common.train.config import train_preset
from common.wire.messages import Heartbeat
from services.actor.config import ActorConfig
from services.actor.core import ActorCore
from services.actor.metrics import ActorMetrics
from services.actor.outbox import Outbox
from services.actor.service import ActorService
from services.host import Host


def run(config: ActorConfig) -> None:
    """Act until SIGINT or SIGTERM; each start is a new actor run (its batches are numbered afresh)."""
    torch.set_num_threads(config.threads)
    train = train_preset(config.preset)
    envs = train.envs if config.envs is None else config.envs
    alpha = train.alpha if config.alpha is None else config.alpha
    seed = secrets.randbelow(2**31) if config.seed is None else config.seed
    run_name, unit = config.bus.run, config.mixture
    actor_run_id = f"{config.name}-{uuid.uuid4().hex[:8]}"
    pool = EnvPool(
        [BreakAndMakeEnv(dataset=train.dataset, split="train", **train.train_env) for _ in range(envs)],
        seed=seed,
    )
    try:
        outbox = Outbox(actor_run_id, max_pending=config.max_pending)
        core = ActorCore(
            pool,
            outbox,
            alpha=alpha,
            unit=unit,
            batch_size=config.batch_size,
            device=config.device,
            warmup_steps=train.expert_warmup_frames,
        )
        metrics = ActorMetrics()
        with Host(config.bus, config.service, metrics.registry) as host:
            service = host.closing(
                ActorService(
                    host.bus,
                    run_name,
                    core,
                    metrics=metrics,
                    credentials=host.credentials,
                    replay_shards=config.replay_shards,
                )
            )
            print(
                f"actor {actor_run_id}: run {run_name!r}, {train.dataset}, {envs} envs, "
                f"alpha {alpha} per {unit}, "
                f"seed {seed}, policy version {core.policy_version}, {host.connected}",
                flush=True,
            )
            started = time.monotonic()
            last = [0]

            def status() -> str:
                steps, every = core.steps, config.service.status_every
                line = (
                    f"actor {actor_run_id}: {steps} steps ({(steps - last[0]) / every:.1f}/s), "
                    f"{core.episodes} episodes, {core.outbox.next_seq} batches sent, "
                    f"{len(core.outbox)} unacked, "
                    f"{core.outbox.resends} resends, policy version {core.policy_version}, "
                    f"rejected {dict(service.rejected)}"
                )
                last[0] = steps
                return line

            def beat() -> Heartbeat:
                figures = {"env_steps_total": float(core.steps), "unacked_batches": float(len(core.outbox))}
                version = core.policy_version
                return Heartbeat("actor", config.name, actor_run_id, time.time(), version, figures)

            # The envs' EGL contexts belong to this thread, so it steps; a side thread prints the status.
            host.reporter(status, name="actor-status", beat=beat)
            service.run_until(host.stop)
            seconds = time.monotonic() - started
        print(
            f"actor {actor_run_id}: stopped after {core.steps} steps in {seconds:.0f} s, "
            f"{len(core.outbox)} batches left unacknowledged",
            flush=True,
        )
    finally:
        for env in pool.envs:
            env.close()
