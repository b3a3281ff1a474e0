"""The pipeline through `instructionet up`: env steps/s into the replay, 1 and 2 actors; learner samples/s."""

from __future__ import annotations

import io
import os
import socket
import statistics
import tempfile
import time
from collections.abc import Sequence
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


def _rates(launcher: Launcher, warmup: float, window: float, windows: int) -> tuple[float, float]:
    """Median over `windows` windows of `window` s, after warmup: env steps/s into the replay, samples/s.

    Each window's rate is its counters' difference over its length: the replay counts inserts in whole
    batches of 64 and the learner in batches of 64 samples, so short slices would only count batches.
    """
    urls = {p.name: p.metrics_url for p in launcher.processes if p.metrics_url}

    def counters() -> tuple[float, float]:
        return (
            total(scrape(urls["replay"]), "inet_replay_inserts_total") or 0.0,
            total(scrape(urls["learner"]), "inet_learner_samples_total") or 0.0,
        )

    deadline = time.monotonic() + 180
    while counters()[1] == 0:  # the learner has trained: everything is up and flowing
        if time.monotonic() > deadline or launcher.exited():
            raise RuntimeError(
                f"the pipeline did not start: {launcher.exited()}; see {launcher.config.out}/logs"
            )
        time.sleep(0.5)
    time.sleep(warmup)
    steps, samples = [], []
    last, last_time = counters(), time.monotonic()
    for _ in range(windows):
        time.sleep(window)
        now, now_time = counters(), time.monotonic()
        steps.append((now[0] - last[0]) / (now_time - last_time))
        samples.append((now[1] - last[1]) / (now_time - last_time))
        last, last_time = now, now_time
    return statistics.median(steps), statistics.median(samples)


def measure(actors: int, folder: Path, warmup: float, window: float, windows: int) -> tuple[float, float]:
    """One `up` with `actors` actor processes: (env steps/s into the replay, learner samples/s)."""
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
    from common.rollout.pool import EnvPool
    from common.train.config import train_preset
    from common.train.loop import policy_config_for
    from common.wire.codec import encode
    from common.wire.weights import to_weights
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
    warmup, window, windows = (3.0, 10.0, 1) if args.quick else (15.0, 20.0, 3)
    print(
        f"instructionet up, rc2-cpu (tiny policy, 8 envs per actor), alpha 0.75, limiter off, "
        f"learner on the CPU, {os.cpu_count()} cores; median of {windows} window(s) of {window:g} s"
    )
    with tempfile.TemporaryDirectory() as tmp:
        one, samples_one = measure(1, Path(tmp), warmup, window, windows)
        print(f"1 actor:  {one:.1f} env steps/s into the replay, learner {samples_one:.1f} samples/s")
        two, samples_two = measure(2, Path(tmp), warmup, window, windows)
        print(f"2 actors: {two:.1f} env steps/s into the replay, learner {samples_two:.1f} samples/s")
    alone = actor_alone(5.0 if args.quick else 20.0)
    print(f"1 actor core alone in this process: {alone:.1f} env steps/s")
    print(f"paper's rig: about {PAPER_RIG_ENV_STEPS_PER_S:g} env steps/s (32 envs, one GPU)")
    report(
        "pipeline",
        {
            "env_steps_per_s_1": round(one, 1),
            "env_steps_per_s_2": round(two, 1),
            "env_steps_2_vs_1": round(two / one, 3) if one else 0.0,
            "learner_samples_per_s": round(statistics.median([samples_one, samples_two]), 1),
            "env_steps_1_vs_paper_rig": round(one / PAPER_RIG_ENV_STEPS_PER_S, 3),
            "actor_alone_env_steps_per_s": round(alone, 1),
        },
        {
            "env_steps_per_s_1": "env steps/s",
            "env_steps_per_s_2": "env steps/s",
            "env_steps_2_vs_1": "ratio",
            "learner_samples_per_s": "samples/s",
            "env_steps_1_vs_paper_rig": "ratio to 46 env steps/s",
            "actor_alone_env_steps_per_s": "env steps/s",
        },
    )


if __name__ == "__main__":
    main()
