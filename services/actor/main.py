"""`instructionet actor`: K envs and the expert acting with the newest weights, until Ctrl-C or SIGTERM."""

from __future__ import annotations

import threading
import time
import uuid
from pathlib import Path

import torch

from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.pool import EnvPool
from common.telemetry.metrics import serve
from common.train.config import TrainConfig
from common.wire.metered import MeteredBus
from common.wire.zenoh_bus import ZenohBus
from services.actor.core import ActorCore
from services.actor.metrics import ActorMetrics
from services.actor.outbox import MAX_PENDING, Outbox
from services.actor.service import ActorService
from services.signals import stop_on_signals


def _report(
    stop: threading.Event, core: ActorCore, service: ActorService, actor_run_id: str, every: float
) -> None:
    last = 0
    while not stop.wait(every):
        steps = core.steps
        print(
            f"actor {actor_run_id}: {steps} steps ({(steps - last) / every:.1f}/s), "
            f"{core.episodes} episodes, {core.outbox.next_seq} batches sent, {len(core.outbox)} unacked, "
            f"{core.outbox.resends} resends, policy version {core.policy_version}, "
            f"rejected {dict(service.rejected)}",
            flush=True,
        )
        last = steps


def run(
    *,
    connect: list[str],
    bus_config: Path | None,
    run_name: str,
    config: TrainConfig,
    envs: int,
    alpha: float,
    unit: str,
    batch_size: int,
    max_pending: int = MAX_PENDING,
    name: str,
    seed: int,
    device: str = "cpu",
    threads: int = 1,
    status_every: float = 10.0,
    metrics_port: int = 0,
    metrics_addr: str = "127.0.0.1",
) -> None:
    """Act until SIGINT or SIGTERM; each start is a new actor run (its batches are numbered afresh)."""
    torch.set_num_threads(threads)
    actor_run_id = f"{name}-{uuid.uuid4().hex[:8]}"
    pool = EnvPool(
        [BreakAndMakeEnv(dataset=config.dataset, split="train", **config.env) for _ in range(envs)], seed=seed
    )
    outbox = Outbox(actor_run_id, max_pending=max_pending)
    core = ActorCore(pool, outbox, alpha=alpha, unit=unit, batch_size=batch_size, device=device)
    metrics = ActorMetrics()
    serve(metrics.registry, metrics_port, metrics_addr)
    bus = MeteredBus(ZenohBus(connect=connect, config_file=bus_config), metrics.registry)
    stop, restore_signals = stop_on_signals()
    service: ActorService | None = None
    try:
        service = ActorService(bus, run_name, core, metrics=metrics)
        print(
            f"actor {actor_run_id}: run {run_name!r}, {config.dataset}, {envs} envs, "
            f"alpha {alpha} per {unit}, "
            f"seed {seed}, policy version {core.policy_version}, connected to {', '.join(connect)}"
            + (f", metrics on http://{metrics_addr}:{metrics_port}/metrics" if metrics_port else ""),
            flush=True,
        )
        started = time.monotonic()
        # The envs' EGL contexts belong to this thread, so it steps; a side thread prints the status.
        reporter = threading.Thread(
            target=_report,
            args=(stop, core, service, actor_run_id, status_every),
            name="actor-status",
            daemon=True,
        )
        reporter.start()
        service.run_until(stop)
        seconds = time.monotonic() - started
        print(
            f"actor {actor_run_id}: stopped after {core.steps} steps in {seconds:.0f} s, "
            f"{len(core.outbox)} batches left unacknowledged",
            flush=True,
        )
    finally:
        restore_signals()
        if service is not None:
            service.close()
        bus.close()
        for env in pool.envs:
            env.close()
