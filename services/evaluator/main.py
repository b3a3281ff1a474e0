"""`instructionet evaluator`: every V-th policy version the learner publishes evaluated, until SIGTERM."""

from __future__ import annotations

from pathlib import Path

import torch

from common.telemetry.metrics import serve
from common.train.config import TrainConfig
from common.wire.metered import MeteredBus
from common.wire.zenoh_bus import ZenohBus
from services.evaluator.core import EvaluatorCore
from services.evaluator.metrics import EvaluatorMetrics
from services.evaluator.service import EvaluatorService
from services.signals import stop_on_signals


def run(
    *,
    connect: list[str],
    bus_config: Path | None = None,
    run_name: str,
    config: TrainConfig,
    preset: str,
    folder: Path,
    episodes: int,
    every: int = 1,
    sample: bool = False,
    labels: bool = True,
    device: str = "cpu",
    threads: int = 1,
    name: str = "evaluator",
    status_every: float = 10.0,
    metrics_port: int = 0,
    metrics_addr: str = "127.0.0.1",
) -> None:
    """Serve until SIGINT or SIGTERM; results.csv in `folder` makes a restart continue after its last row."""
    torch.set_num_threads(threads)
    core = EvaluatorCore(
        config,
        folder,
        episodes=episodes,
        sample=sample,
        labels=labels,
        device=device,
        preset=preset,
        run=run_name,
    )
    metrics = EvaluatorMetrics()
    bus = MeteredBus(ZenohBus(connect=connect, config_file=bus_config), metrics.registry)
    serve(metrics.registry, metrics_port, metrics_addr)
    stop, restore_signals = stop_on_signals()
    service: EvaluatorService | None = None
    try:
        service = EvaluatorService(bus, run_name, core, every=every, name=name, metrics=metrics)
        resumed = "" if core.last_version is None else f", resuming after version {core.last_version}"
        acting = ("sampled" if sample else "argmax") + (", expert labels" if labels else "")
        print(
            f"evaluator {name}: run {run_name!r}, {core.dataset}, {episodes} episodes ({acting}) "
            f"every {every} versions, on {device}, results in {folder}{resumed}, "
            f"connected to {', '.join(connect)}"
            + (f", metrics on http://{metrics_addr}:{metrics_port}/metrics" if metrics_port else ""),
            flush=True,
        )
        while not stop.wait(status_every):
            report = service.last_report
            scores = (
                "none yet"
                if report is None
                else f"version {report.policy_version}: f1b {report.f1b:.3f} f1e {report.f1e:.3f} "
                f"f1a {report.f1a:.3f} aed {report.aed:.3f}"
            )
            print(
                f"evaluator {name}: {service.evaluations} evaluations, last {scores}, "
                f"pending {service.pending}, {service.failures} failures, rejected {dict(service.rejected)}",
                flush=True,
            )
    finally:
        restore_signals()
        if service is not None:
            service.close()
        bus.close()
    print(f"evaluator {name}: stopped after {service.evaluations} evaluations", flush=True)
