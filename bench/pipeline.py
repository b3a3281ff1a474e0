"""The pipeline through `instructionet up`: env steps/s into the replay, 1 and 2 actors; learner samples/s."""

from __future__ import annotations

import io
import os
import socket
import statistics
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bench.common import parse_args, report
from services.launcher.main import Launcher
from services.launcher.plan import UpConfig
from services.launcher.progress import scrape, total

PAPER_RIG_ENV_STEPS_PER_S = 46.0
"""The paper's rig: about 46 env steps/s for 32 envs and one GPU (section 4)."""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Rates:
    """One `up` run's figures over its measured windows."""

    env_steps_per_s: float
    """Median over the windows of env steps/s into the replay."""
    samples_per_s: float
    """Median over the windows of learner samples/s."""
    cores: dict[str, float]
    """Cores each process used over all the windows (process_cpu_seconds_total / wall seconds)."""
    actor_env_steps_per_cpu_s: float
    """Env steps into the replay per CPU second of the actors together, over all the windows."""


def _rates(launcher: Launcher, warmup: float, window: float, windows: int) -> Rates:
    """Rates over `windows` windows of `window` s, after warmup, from every service's /metrics.

    Each window's rate is its counters' difference over its length: the replay counts inserts in whole
    batches of 64 and the learner in batches of 64 samples, so short slices would only count batches.
    """
    urls = {p.name: p.metrics_url for p in launcher.processes if p.metrics_url}

    def snapshot() -> tuple[float, dict[str, dict]]:
        return time.monotonic(), {name: scrape(url) for name, url in urls.items()}

    def steps_and_samples(scrapes: dict[str, dict]) -> tuple[float, float]:
        return (
            total(scrapes["replay"], "inet_replay_inserts_total") or 0.0,
            total(scrapes["learner"], "inet_learner_samples_total") or 0.0,
        )

    def cpu(scrapes: dict[str, dict]) -> dict[str, float]:
        return {name: total(found, "process_cpu_seconds_total") or 0.0 for name, found in scrapes.items()}

    deadline = time.monotonic() + 180
    while steps_and_samples(snapshot()[1])[1] == 0:  # the learner has trained: all up and flowing
        if time.monotonic() > deadline or launcher.exited():
            raise RuntimeError(
                f"the pipeline did not start: {launcher.exited()}; see {launcher.config.out}/logs"
            )
        time.sleep(0.5)
    time.sleep(warmup)
    first = last = snapshot()
    steps, samples = [], []
    for _ in range(windows):
        time.sleep(window)
        now = snapshot()
        (s0, n0), (s1, n1) = steps_and_samples(last[1]), steps_and_samples(now[1])
        steps.append((s1 - s0) / (now[0] - last[0]))
        samples.append((n1 - n0) / (now[0] - last[0]))
        last = now
    seconds = last[0] - first[0]
    start_cpu = cpu(first[1])
    used = {name: after - start_cpu[name] for name, after in cpu(last[1]).items()}
    actor_cpu = sum(value for name, value in used.items() if name.startswith("actor"))
    inserted = steps_and_samples(last[1])[0] - steps_and_samples(first[1])[0]
    return Rates(
        env_steps_per_s=statistics.median(steps),
        samples_per_s=statistics.median(samples),
        cores={name: value / seconds for name, value in used.items()},
        actor_env_steps_per_cpu_s=inserted / actor_cpu if actor_cpu else 0.0,
    )


def measure(actors: int, folder: Path, warmup: float, window: float, windows: int) -> Rates:
    """One `up` with `actors` actor processes: its rates and where the cores went."""
    config = UpConfig(
        preset="rc2-cpu",
        actors=actors,
        out=folder / f"actors{actors}",
        run=f"pipeline{actors}",
        router_port=_free_port(),
        metrics_base=_free_port(),  # the next few ports are almost always free too; `up` checks
        alpha=0.75,
        samples_per_insert=0,  # actors run free: this measures their throughput, not the limiter's
        min_size=256,
        eval_every=1_000_000,  # the evaluator scores version 0 once, then stays out of the way
        eval_episodes=1,
        device="cpu",
    )
    launcher = Launcher(config, io.StringIO())
    try:
        launcher.start()
        return _rates(launcher, warmup, window, windows)
    finally:
        launcher.stop()


def actor_alone(seconds: float) -> float:
    """Env steps/s of one actor core alone in this process (8 envs, alpha 0.75, untrained tiny weights).

    The same ticks and batches as `instructionet actor`, without the other services on the machine:
    what one actor process does on a core of its own, the figure the 2-core `up` runs cannot show.
    """
    import torch

    from common.env.break_and_make import BreakAndMakeEnv
    from common.policy.network import InstructioNet
    from common.policy.weights import to_weights
    from common.rollout.pool import EnvPool
    from common.train.config import train_preset
    from common.train.model import policy_config_for
    from common.wire.codec import encode
    from services.actor.core import ActorCore
    from services.actor.outbox import Outbox

    torch.set_num_threads(1)
    config = train_preset("rc2-cpu")
    pool = EnvPool(
        [BreakAndMakeEnv(dataset=config.dataset, split="train") for _ in range(config.envs)], seed=1
    )
    core = ActorCore(pool, Outbox("bench", max_pending=1 << 30), alpha=0.75)
    core.load_weights(to_weights(InstructioNet(policy_config_for(config)), "bench", 1))
    for _ in range(5):  # shader compiles, first resets
        core.tick()
    start, first = time.perf_counter(), core.steps
    while time.perf_counter() - start < seconds:
        for batch in core.tick().batches:
            encode(batch)
    rate = (core.steps - first) / (time.perf_counter() - start)
    for env in pool.envs:
        env.close()
    return rate


def main(argv: Sequence[str] | None = None) -> None:
    """Run 1 actor, then 2 actors, each through its own `instructionet up`.

    --cores is accepted and ignored: the services are separate processes with the whole machine.
    """
    args = parse_args(__doc__ or "", argv)
    warmup, window, windows = (2.0, 6.0, 1) if args.quick else (15.0, 20.0, 3)
    print(
        f"instructionet up, rc2-cpu (tiny policy, 8 envs per actor), alpha 0.75, limiter off, "
        f"learner on the CPU, {os.cpu_count()} cores; median of {windows} window(s) of {window:g} s"
    )
    with tempfile.TemporaryDirectory() as tmp:
        one = measure(1, Path(tmp), warmup, window, windows)
        _print_run(1, one)
        two = measure(2, Path(tmp), warmup, window, windows)
        _print_run(2, two)
    alone = actor_alone(5.0 if args.quick else 20.0)
    print(f"1 actor core alone in this process: {alone:.1f} env steps/s")
    print(f"paper's rig: about {PAPER_RIG_ENV_STEPS_PER_S:g} env steps/s (32 envs, one GPU)")
    efficiency = one.actor_env_steps_per_cpu_s
    report(
        "pipeline",
        {
            "env_steps_per_s_1": round(one.env_steps_per_s, 1),
            "env_steps_per_s_2": round(two.env_steps_per_s, 1),
            "env_steps_2_vs_1": round(two.env_steps_per_s / one.env_steps_per_s, 3)
            if one.env_steps_per_s
            else 0.0,
            "learner_samples_per_s": round(statistics.median([one.samples_per_s, two.samples_per_s]), 1),
            "env_steps_1_vs_paper_rig": round(one.env_steps_per_s / PAPER_RIG_ENV_STEPS_PER_S, 3),
            "actor_alone_env_steps_per_s": round(alone, 1),
            "cpu_cores": float(os.cpu_count() or 0),
            "cores_used_1": round(sum(one.cores.values()), 2),
            "cores_used_2": round(sum(two.cores.values()), 2),
            "actor_env_steps_per_cpu_s_1": round(efficiency, 1),
            "actor_env_steps_per_cpu_s_2": round(two.actor_env_steps_per_cpu_s, 1),
            "actor_cpu_efficiency_2_vs_1": round(two.actor_env_steps_per_cpu_s / efficiency, 3)
            if efficiency
            else 0.0,
        },
        {
            "env_steps_per_s_1": "env steps/s",
            "env_steps_per_s_2": "env steps/s",
            "env_steps_2_vs_1": "ratio",
            "learner_samples_per_s": "samples/s",
            "env_steps_1_vs_paper_rig": "ratio to 46 env steps/s",
            "actor_alone_env_steps_per_s": "env steps/s",
            "cpu_cores": "cores (os.cpu_count)",
            "cores_used_1": "cores, all services (process_cpu_seconds_total rate)",
            "cores_used_2": "cores, all services (process_cpu_seconds_total rate)",
            "actor_env_steps_per_cpu_s_1": "env steps per actor CPU second",
            "actor_env_steps_per_cpu_s_2": "env steps per actor CPU second",
            "actor_cpu_efficiency_2_vs_1": "ratio (1: two actors cost per step what one does)",
        },
    )


def _print_run(actors: int, rates: Rates) -> None:
    cores = ", ".join(f"{name} {value:.2f}" for name, value in sorted(rates.cores.items()))
    print(
        f"{actors} actor(s): {rates.env_steps_per_s:.1f} env steps/s into the replay, learner "
        f"{rates.samples_per_s:.1f} samples/s; cores used: {cores} "
        f"(total {sum(rates.cores.values()):.2f}); {rates.actor_env_steps_per_cpu_s:.1f} env steps "
        "per actor CPU second"
    )


if __name__ == "__main__":
    main()
