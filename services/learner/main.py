"""`instructionet learner`: the learner service on the bus until Ctrl-C or SIGTERM, printing its status."""

from __future__ import annotations

import threading
from pathlib import Path

import torch

from common.telemetry.metrics import serve
from common.wire.metered import MeteredBus
from common.wire.zenoh_bus import ZenohBus
from services.learner.core import LearnerCore
from services.learner.metrics import LearnerMetrics
from services.learner.service import LearnerService
from services.signals import stop_on_signals


def run(
    *,
    connect: list[str],
    bus_config: Path | None = None,
    run_name: str,
    preset: str,
    folder: Path,
    device: str = "auto",
    publish_every: int = 50,
    checkpoint_every: int = 200,
    batch_size: int | None = None,
    name: str = "learner",
    status_every: float = 10.0,
    metrics_port: int = 0,
    metrics_addr: str = "127.0.0.1",
    threads: int | None = None,
) -> None:
    """Train until SIGINT or SIGTERM; the checkpoint in `folder` makes a restart continue where it was.

    Raises:
        BaseException: whatever stopped the training loop other than a signal (after a checkpoint).
    """
    if threads is not None:
        torch.set_num_threads(threads)
    core = LearnerCore(
        preset,
        folder,
        device=device,
        publish_every=publish_every,
        checkpoint_every=checkpoint_every,
        name=name,
    )
    metrics = LearnerMetrics()
    bus = MeteredBus(ZenohBus(connect=connect, config_file=bus_config), metrics.registry)
    serve(metrics.registry, metrics_port, metrics_addr)
    service = LearnerService(bus, run_name, core, name=name, batch_size=batch_size, metrics=metrics)
    stop, restore_signals = stop_on_signals()
    failure: list[BaseException] = []

    def _train() -> None:
        try:
            service.serve(stop)
        except BaseException as exc:  # reported by the main thread, which stops everything cleanly
            failure.append(exc)
            stop.set()

    state = f"resumed at step {core.train_steps}" if core.resumed else "fresh"
    print(
        f"learner {name}: run {run_name!r}, preset {preset}, {core.learner_run_id} on {core.device}, "
        f"{state}, policy version {core.policy_version}, folder {folder}, connected to {', '.join(connect)}"
        + (f", metrics on http://{metrics_addr}:{metrics_port}/metrics" if metrics_port else ""),
        flush=True,
    )
    trainer = threading.Thread(target=_train, name="learner-train", daemon=True)
    trainer.start()
    try:
        while not stop.wait(status_every):
            loss = service.figures.get("loss")
            print(
                f"learner {name}: {core.train_steps} steps, {core.samples} samples, "
                f"version {core.policy_version}, loss {'-' if loss is None else f'{loss:.3f}'}, "
                f"{service.samples_per_second:.1f} samples/s, blocked {service.blocked_seconds:.0f} s, "
                f"{service.actors_alive} actors, rejected {dict(service.rejected)}",
                flush=True,
            )
    finally:
        stop.set()
        trainer.join()
        restore_signals()
        service.close()
        bus.close()
        print(
            f"learner {name}: stopped at step {core.train_steps}, version {core.policy_version}, "
            f"checkpoint in {folder}",
            flush=True,
        )
    if failure:
        raise failure[0]
