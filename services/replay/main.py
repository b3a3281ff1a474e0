"""`instructionet replay`: the replay service on the bus until Ctrl-C or SIGTERM, printing its status."""

from __future__ import annotations

import time
import uuid

from common.wire.labels import by_mode
from common.wire.messages import Heartbeat
from services.host import Host
from services.replay.config import ReplayConfig
from services.replay.core import ReplayCore
from services.replay.limiter import SamplesPerInsert
from services.replay.metrics import ReplayMetrics
from services.replay.service import ReplayService


def run(config: ReplayConfig) -> None:
    """Serve until SIGINT or SIGTERM; the journal in `config.folder` makes a restart continue where it was."""
    ratio, name, run_name = config.samples_per_insert, config.name, config.bus.run
    limiter = None if ratio is None else SamplesPerInsert(ratio, config.min_size, config.tolerance)
    core = ReplayCore(config.folder, config.capacity, limiter, mode_weights=by_mode(config.mode_weights))
    metrics = ReplayMetrics()
    metrics.quarantined.set(core.quarantined)
    with Host(config.bus, config.service, metrics.registry) as host:
        service = host.closing(
            ReplayService(
                host.bus,
                run_name,
                core,
                name=name,
                shard=config.shard,
                metrics=metrics,
                max_sample=config.max_sample,
                credentials=host.credentials,
            )
        )
        shard = "" if config.shard is None else f", shard {config.shard}"
        weights = ", ".join(f"{mode}={w:g}" for mode, w in config.mode_weights.items())
        sampling = f", sampling by mode weight ({weights})" if weights else ""
        print(
            f"replay {name}: run {run_name!r}{shard}{sampling}, "
            f"{len(core.store)} transitions restored from {config.folder} "
            f"({core.quarantined} journal records quarantined), capacity {config.capacity}, {host.connected}",
            flush=True,
        )
        run_id = f"{name}-{uuid.uuid4().hex[:8]}"
        host.report(
            lambda: (
                f"replay {name}: {len(core.store)} held, {core.store.inserted} inserted, "
                f"{service.acked} acked, {core.duplicates} duplicates, rejected {dict(service.rejected)}"
            ),
            lambda: Heartbeat(
                "replay",
                name,
                run_id,
                time.time(),
                -1,
                {
                    "held": float(len(core.store)),
                    "inserts_total": float(core.store.inserted),
                    "acked_total": float(service.acked),
                },
            ),
        )
    print(f"replay {name}: stopped with {core.store.inserted} inserted", flush=True)
