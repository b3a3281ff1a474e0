"""`instructionet evaluator`: every V-th policy version the learner publishes evaluated, until SIGTERM."""

from __future__ import annotations

import time
import uuid

import torch

from common.wire.messages import Heartbeat
from services.evaluator.config import EvaluatorConfig, resolve_device
from services.evaluator.core import EvaluatorCore
from services.evaluator.metrics import EvaluatorMetrics
from services.evaluator.service import EvaluatorService
from services.host import Host


def run(config: EvaluatorConfig) -> None:
    """Serve until SIGINT or SIGTERM; results.csv in its folder makes a restart go on after its last row."""
    torch.set_num_threads(config.threads)
    name, run_name, device = config.name, config.bus.run, resolve_device(config.device)
    core = EvaluatorCore(
        config.train_config(),
        config.folder,
        episodes=config.episodes,
        sample=config.sample,
        labels=config.labels,
        device=device,
        preset=config.preset,
        run=run_name,
    )
    metrics = EvaluatorMetrics()
    with Host(config.bus, config.service, metrics.registry) as host:
        service = host.closing(
            EvaluatorService(
                host.bus,
                run_name,
                core,
                every=config.every,
                name=name,
                metrics=metrics,
                credentials=host.credentials,
            )
        )
        resumed = "" if core.last_version is None else f", resuming after version {core.last_version}"
        acting = ("sampled" if config.sample else "argmax") + (", expert labels" if config.labels else "")
        print(
            f"evaluator {name}: run {run_name!r}, {core.dataset}, {config.episodes} episodes ({acting}) "
            f"every {config.every} versions, on {device}, results in {config.folder}{resumed}, "
            f"{host.connected}",
            flush=True,
        )

        def status() -> str:
            report = service.last_report
            scores = (
                "none yet"
                if report is None
                else f"version {report.policy_version}: f1b {report.f1b:.3f} f1e {report.f1e:.3f} "
                f"f1a {report.f1a:.3f} aed {report.aed:.3f}"
            )
            return (
                f"evaluator {name}: {service.evaluations} evaluations, last {scores}, "
                f"pending {service.pending}, {service.failures} failures, rejected {dict(service.rejected)}"
            )

        run_id = f"{name}-{uuid.uuid4().hex[:8]}"

        def beat() -> Heartbeat:
            report = service.last_report
            version = -1 if report is None else report.policy_version
            figures = {"evaluations_total": float(service.evaluations)}
            figures |= {} if report is None else {"f1a": report.f1a, "f1b": report.f1b}
            return Heartbeat("evaluator", name, run_id, time.time(), version, figures)

        host.report(status, beat)
    print(f"evaluator {name}: stopped after {service.evaluations} evaluations", flush=True)
