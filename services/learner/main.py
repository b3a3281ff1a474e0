"""`instructionet learner`: the learner service on the bus until Ctrl-C or SIGTERM, printing its status."""

from __future__ import annotations

import time

import torch

from common.train.config import train_preset
from common.train.learner import LearnerCore
from common.train.probe import HeldOutProbe
from common.wire.messages import Heartbeat
from services.host import Host
from services.learner.config import LearnerConfig
from services.learner.metrics import LearnerMetrics
from services.learner.service import LearnerService


def run(config: LearnerConfig) -> None:
    """Train until SIGINT or SIGTERM; the checkpoint in `config.folder` makes a restart continue where it was.

    Raises:
        BaseException: whatever stopped the training loop other than a signal (after a checkpoint).
    """
    torch.set_num_threads(config.threads)
    name, run_name, folder = config.name, config.bus.run, config.folder
    train = train_preset(config.preset)
    probe = HeldOutProbe(train, train.heldout_states) if train.heldout_states else None  # EGL renders it
    core = LearnerCore(
        train,
        folder,
        preset=config.preset,
        device=config.device,
        publish_every=config.publish_every,
        checkpoint_every=config.checkpoint_every,
        name=name,
        compile=config.compile,
    )
    metrics = LearnerMetrics()
    with Host(config.bus, config.service, metrics.registry) as host:
        service = host.closing(
            LearnerService(
                host.bus,
                run_name,
                core,
                name=name,
                batch_size=config.batch_size,
                metrics=metrics,
                probe=probe,
                credentials=host.credentials,
                replay_shards=config.replay_shards,
            )
        )
        state = f"resumed at step {core.train_steps}" if core.resumed else "fresh"
        print(
            f"learner {name}: run {run_name!r}, preset {config.preset}, "
            f"{core.learner_run_id} on {core.device}, "
            f"{state}, policy version {core.policy_version}, folder {folder}, {host.connected}",
            flush=True,
        )
        host.thread(service.serve, name="learner-train")

        def status() -> str:
            loss = service.figures.get("loss")
            return (
                f"learner {name}: {core.train_steps} steps, {core.samples} samples, "
                f"version {core.policy_version}, loss {'-' if loss is None else f'{loss:.3f}'}, "
                f"{service.samples_per_second:.1f} samples/s, blocked {service.blocked_seconds:.0f} s, "
                f"{service.actors_alive} actors, rejected {dict(service.rejected)}"
            )

        def beat() -> Heartbeat:
            figures = {"train_steps_total": float(core.train_steps), "samples_total": float(core.samples)}
            figures |= {"loss": service.figures["loss"]} if "loss" in service.figures else {}
            return Heartbeat("learner", name, core.learner_run_id, time.time(), core.policy_version, figures)

        host.report(status, beat)
    print(
        f"learner {name}: stopped at step {core.train_steps}, version {core.policy_version}, "
        f"checkpoint in {folder}",
        flush=True,
    )
    host.raise_failure()
