"""`instructionet replay`: the replay service on the bus until Ctrl-C or SIGTERM, printing its status."""

from __future__ import annotations

from pathlib import Path

from common.telemetry.metrics import serve
from common.wire.metered import MeteredBus
from common.wire.zenoh_bus import ZenohBus
from services.replay.core import ReplayCore
from services.replay.limiter import SamplesPerInsert
from services.replay.metrics import ReplayMetrics
from services.replay.service import ReplayService
from services.signals import stop_on_signals


def run(
    *,
    connect: list[str],
    bus_config: Path | None = None,
    run_name: str,
    folder: Path,
    capacity: int,
    samples_per_insert: float | None,
    min_size: int,
    tolerance: float,
    name: str,
    status_every: float = 10.0,
    metrics_port: int = 0,
    metrics_addr: str = "127.0.0.1",
) -> None:
    """Serve until SIGINT or SIGTERM; the journal in `folder` makes a restart continue where it was."""
    limiter = (
        None if samples_per_insert is None else SamplesPerInsert(samples_per_insert, min_size, tolerance)
    )
    core = ReplayCore(folder, capacity, limiter)
    metrics = ReplayMetrics()
    bus = MeteredBus(ZenohBus(connect=connect, config_file=bus_config), metrics.registry)
    serve(metrics.registry, metrics_port, metrics_addr)
    service = ReplayService(bus, run_name, core, name=name, metrics=metrics)
    stop, restore_signals = stop_on_signals()
    print(
        f"replay {name}: run {run_name!r}, {len(core.store)} transitions restored from {folder}, "
        f"capacity {capacity}, connected to {', '.join(connect)}"
        + (f", metrics on http://{metrics_addr}:{metrics_port}/metrics" if metrics_port else ""),
        flush=True,
    )
    try:
        while not stop.wait(status_every):
            print(
                f"replay {name}: {len(core.store)} held, {core.store.inserted} inserted, "
                f"{service.acked} acked, {core.duplicates} duplicates, rejected {dict(service.rejected)}",
                flush=True,
            )
    finally:
        restore_signals()
        service.close()
        bus.close()
        print(f"replay {name}: stopped with {core.store.inserted} inserted", flush=True)
