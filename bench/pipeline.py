"""The pipeline through `instructionet up`: env steps/s into the replay for N actors; learner samples/s.

`--actors 1,2,4` runs one `up` per N (default 1,2); `--learner cpu|cuda` trains beside them (default
cpu), `--learner none` starts no learner and no evaluator: the replay's limiter is open and the actors
act with the expert alone, so the figures are the actors', the replay's and the router's own scaling.
Every service runs signed, as `up` runs it. The router's CPU comes from /proc (it serves no /metrics).
"""

from __future__ import annotations

import argparse
import io
import os
import socket
import statistics
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bench.codec import signing_ms
from bench.common import parse_args, report
from bench.scenes import rendered_steps
from common.train.transitions import batch_from_steps
from common.wire.codec import encode
from services.actor.config import ActorConfig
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
    router_cores: float
    """Cores the router process used over all the windows."""


def process_cpu_seconds(pid: int) -> float:
    """CPU seconds (user + system) process `pid` has used, from /proc/PID/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _rates(launcher: Launcher, warmup: float, window: float, windows: int) -> Rates:
    """Rates over `windows` windows of `window` s, after warmup, from every service's /metrics.

    Each window's rate is its counters' difference over its length: the replay counts inserts in whole
    batches of 64 and the learner in batches of 64 samples, so short slices would only count batches.
    """
    urls = {p.name: p.metrics_url for p in launcher.processes if p.metrics_url}
    learning = "learner" in urls
    router = launcher.running["router"].pid

    def snapshot() -> tuple[float, dict[str, dict], float]:
        return (
            time.monotonic(),
            {name: scrape(url) for name, url in urls.items()},
            process_cpu_seconds(router),
        )

    def steps_and_samples(scrapes: dict[str, dict]) -> tuple[float, float]:
        return (
            total(scrapes["replay"], "inet_replay_inserts_total") or 0.0,
            total(scrapes.get("learner", {}), "inet_learner_samples_total") or 0.0,
        )

    def cpu(scrapes: dict[str, dict]) -> dict[str, float]:
        return {name: total(found, "process_cpu_seconds_total") or 0.0 for name, found in scrapes.items()}

    deadline = time.monotonic() + 180
    # All up and flowing: the learner has trained (without one: the replay has stored a batch).
    while steps_and_samples(snapshot()[1])[1 if learning else 0] == 0:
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
        router_cores=(last[2] - first[2]) / seconds,
    )


def measure(
    actors: int, learner: str, folder: Path, warmup: float, window: float, windows: int, min_size: int = 256
) -> Rates:
    """One `up` with `actors` actor processes (and a learner on `learner`, or none): its rates and cores.

    `min_size`: the transitions the replay holds before it serves samples (the learner starts then).
    """
    config = UpConfig(
        preset="rc2-cpu",
        actors=actors,
        out=folder / f"actors{actors}",
        run=f"pipeline{actors}",
        router_port=_free_port(),
        metrics_base=_free_port(),  # the next few ports are almost always free too; `up` checks
        alpha=0.75,
        samples_per_insert=0,  # actors run free: this measures their throughput, not the limiter's
        min_size=min_size,
        eval_every=1_000_000,  # the evaluator scores version 0 once, then stays out of the way
        eval_episodes=1,
        device="cpu" if learner == "none" else learner,
        learn=learner != "none",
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


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--actors",
        type=_counts,
        default=(1, 2),
        metavar="N,N,...",
        help="actor processes of each run (default 1,2; the first is the base of scaling_N_vs_1)",
    )
    parser.add_argument(
        "--learner",
        choices=("none", "cpu", "cuda"),
        default="cpu",
        help="where the learner trains (none: no learner, no evaluator, the limiter open; default cpu)",
    )


def _counts(text: str) -> tuple[int, ...]:
    try:
        counts = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a list of actor counts: {text!r}") from None
    if not counts or min(counts) < 1 or len(set(counts)) != len(counts):
        raise argparse.ArgumentTypeError(f"actor counts must be distinct and >= 1, got {text!r}")
    return counts


def main(argv: Sequence[str] | None = None) -> None:
    """Run `up` once per actor count and print the figures, then the JSON line.

    --cores is accepted and ignored: the services are separate processes with the whole machine.
    """
    args = parse_args(__doc__ or "", argv, _arguments)
    if args.learner == "cuda":
        import torch

        if not torch.cuda.is_available():
            print("error: --learner cuda: no CUDA device here", file=sys.stderr)
            raise SystemExit(2)
    warmup, window, windows = (1.0, 4.0, 1) if args.quick else (15.0, 20.0, 3)
    print(
        f"instructionet up, rc2-cpu (tiny policy, 8 envs per actor), alpha 0.75, limiter off, "
        f"learner {args.learner}, {os.cpu_count()} cores; median of {windows} window(s) of {window:g} s"
    )
    runs: dict[int, Rates] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.actors:
            # --quick: the learner starts on the first batch of 64, not after four.
            runs[n] = measure(n, args.learner, Path(tmp), warmup, window, windows, 64 if args.quick else 256)
            _print_run(n, runs[n])
    alone = actor_alone(3.0 if args.quick else 20.0)
    print(f"1 actor core alone in this process: {alone:.1f} env steps/s")
    print(f"paper's rig: about {PAPER_RIG_ENV_STEPS_PER_S:g} env steps/s (32 envs, one GPU)")
    base_n = args.actors[0]
    base = runs[base_n]
    efficiency = base.actor_env_steps_per_cpu_s
    # What signing adds to an actor's CPU per env step: a batch of its size signed, against the CPU the
    # measured actor spent on the steps of one batch (the services above ran signed, as `up` runs them).
    batch = batch_from_steps("actor0-0000beef", 0, rendered_steps(ActorConfig.batch_size, "rc-2"))
    sign_ms = signing_ms(encode(batch), 50)[0]
    signing = sign_ms / 1000 * efficiency / ActorConfig.batch_size
    print(
        f"signing a batch of {ActorConfig.batch_size}: {sign_ms:.2f} ms, "
        f"{signing:.2%} of the actor's CPU a step"
    )
    figures: dict[str, float] = {}
    units: dict[str, str] = {}
    for n, rates in runs.items():
        figures[f"env_steps_per_s_{n}"] = round(rates.env_steps_per_s, 1)
        figures[f"scaling_{n}_vs_{base_n}"] = (
            round(rates.env_steps_per_s / base.env_steps_per_s, 3) if base.env_steps_per_s else 0.0
        )
        figures[f"cores_used_{n}"] = round(sum(rates.cores.values()) + rates.router_cores, 2)
        figures[f"replay_cores_used_{n}"] = round(rates.cores.get("replay", 0.0), 3)
        figures[f"router_cores_used_{n}"] = round(rates.router_cores, 3)
        figures[f"actor_env_steps_per_cpu_s_{n}"] = round(rates.actor_env_steps_per_cpu_s, 1)
        units |= {
            f"env_steps_per_s_{n}": "env steps/s",
            f"scaling_{n}_vs_{base_n}": "ratio of env steps/s",
            f"cores_used_{n}": "cores, all services and the router",
            f"replay_cores_used_{n}": "cores (process_cpu_seconds_total rate)",
            f"router_cores_used_{n}": "cores (/proc utime + stime rate)",
            f"actor_env_steps_per_cpu_s_{n}": "env steps per actor CPU second",
        }
    if 1 in runs and 2 in runs and runs[1].env_steps_per_s:
        figures["env_steps_2_vs_1"] = round(runs[2].env_steps_per_s / runs[1].env_steps_per_s, 3)
        figures["actor_cpu_efficiency_2_vs_1"] = round(
            runs[2].actor_env_steps_per_cpu_s / runs[1].actor_env_steps_per_cpu_s, 3
        )
        units |= {
            "env_steps_2_vs_1": "ratio",
            "actor_cpu_efficiency_2_vs_1": "ratio (1: two actors cost per step what one does)",
        }
    if args.learner != "none":
        figures["learner_samples_per_s"] = round(statistics.median(r.samples_per_s for r in runs.values()), 1)
        units["learner_samples_per_s"] = "samples/s"
    figures |= {
        "env_steps_1_vs_paper_rig": round(base.env_steps_per_s / PAPER_RIG_ENV_STEPS_PER_S, 3),
        "actor_alone_env_steps_per_s": round(alone, 1),
        "cpu_cores": float(os.cpu_count() or 0),
        "signing_actor_cpu_fraction": round(signing, 5),
    }
    units |= {
        "env_steps_1_vs_paper_rig": f"ratio of {base_n} actor(s) to 46 env steps/s",
        "actor_alone_env_steps_per_s": "env steps/s",
        "cpu_cores": "cores (os.cpu_count)",
        "signing_actor_cpu_fraction": "fraction of an actor's CPU a step spent signing (at most 0.02)",
    }
    report("pipeline", figures, units)


def _print_run(actors: int, rates: Rates) -> None:
    cores = ", ".join(f"{name} {value:.2f}" for name, value in sorted(rates.cores.items()))
    print(
        f"{actors} actor(s): {rates.env_steps_per_s:.1f} env steps/s into the replay, learner "
        f"{rates.samples_per_s:.1f} samples/s; cores used: {cores}, router {rates.router_cores:.2f} "
        f"(total {sum(rates.cores.values()):.2f}); {rates.actor_env_steps_per_cpu_s:.1f} env steps "
        "per actor CPU second"
    )


if __name__ == "__main__":
    main()
