"""The checks of `make test-compose`: deploy/compose.yaml up on host networking, watched by Prometheus.

Run by scripts/test_compose.sh once its dockerd runs and the image is built (DOCKER_HOST set):
    python -m tests.deploy.compose_check --image IMAGE --work DIR [--project NAME]
It starts Debian's Prometheus on the host (deploy/prometheus/prometheus.host.yml, free ports), runs
`docker-compose up` with deploy/compose.host.yaml and one actor, then scales to two, and asserts through
Prometheus' HTTP API that every target is up, env steps and train steps rise, weight versions advance
(at the learner and at the actors), and that an evaluation MCAP appears in the evaluator's volume.
It ends with one JSON line of figures; `docker-compose down -v` runs whatever happens.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from common.wire.signing import make_keys
from tests.deploy.prom import Prometheus, free_ports, host_config, wait_for, write_targets

ROOT = Path(__file__).resolve().parents[2]
FILES = ["-f", str(ROOT / "deploy" / "compose.yaml"), "-f", str(ROOT / "deploy" / "compose.host.yaml")]
ACTOR_PORTS = 8
"""Metrics ports the actors' entrypoint may pick from (INET_ACTOR_METRICS_PORTS)."""
WINDOW = 20
"""Seconds each throughput figure is averaged over (Prometheus scrapes every second)."""


def compose(project: str, env: dict[str, str], *args: str, check: bool = True) -> str:
    """docker-compose with deploy/'s two files; its output (printed when it fails)."""
    run = subprocess.run(
        ["docker-compose", "-p", project, *FILES, *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        timeout=300,
    )
    if check and run.returncode != 0:
        raise AssertionError(f"docker-compose {' '.join(args)} exited {run.returncode}:\n{run.stdout}")
    return run.stdout


def actor_ports(ports: list[int]) -> list[int]:
    """The ports of `ports` where an actor serves its metrics."""
    found = []
    for port in ports:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=2) as response:
                if b"inet_actor_env_steps_total" in response.read():
                    found.append(port)
        except OSError:
            continue
    return found


def volume_folder(project: str, volume: str) -> Path:
    """Where dockerd keeps a named volume's files (we are root, so the test reads them directly)."""
    out = subprocess.run(
        ["docker", "volume", "inspect", "-f", "{{.Mountpoint}}", f"{project}_{volume}"],
        capture_output=True,
        text=True,
        check=True,
    )
    return Path(out.stdout.strip())


def check(image: str, work: Path, project: str) -> dict[str, float]:
    """Up, checks, scale, checks; returns the figures. The caller runs `down`."""
    router, replay, learner, evaluator, prom_port, *actor_range = free_ports(5 + ACTOR_PORTS)
    env = {
        **os.environ,
        "INET_IMAGE": image,
        "INET_RUN": "compose",
        "INET_ROUTER_PORT": str(router),
        "INET_REPLAY_METRICS_PORT": str(replay),
        "INET_LEARNER_METRICS_PORT": str(learner),
        "INET_EVALUATOR_METRICS_PORT": str(evaluator),
        "INET_ACTOR_METRICS_PORTS": f"{actor_range[0]}-{actor_range[-1]}",
        # Short and small: a version every few steps, one-episode evaluations of every second version,
        # and a replay limiter wide enough that the actors run free (their throughput is a figure).
        "INET_REPLAY_MIN_SIZE": "64",
        "INET_REPLAY_TOLERANCE": "1000000000",
        "INET_PUBLISH_EVERY": "5",
        "INET_EVAL_EPISODES": "1",
        "INET_EVAL_EVERY": "2",
    }
    # The services sign what they send and trust only the run's keys (deploy/compose.yaml's secrets).
    make_keys(work / "keys", ["learner", "replay", "evaluator", "actor"])
    env["INET_KEYS"] = str(work / "keys")
    actors_file = work / "actors.json"
    write_targets(actors_file, [])
    targets = {
        "replay": [f"127.0.0.1:{replay}"],
        "learner": [f"127.0.0.1:{learner}"],
        "evaluator": [f"127.0.0.1:{evaluator}"],
    }
    prom = Prometheus(host_config(targets, actors_file), work / "prometheus", prom_port)
    try:
        return _run(prom, project, env, actors_file, actor_range)
    finally:
        prom.stop()


def _actors_up(prom: Prometheus, actors_file: Path, actor_range: list[int], count: int) -> bool:
    ports = actor_ports(actor_range)
    write_targets(actors_file, [f"127.0.0.1:{p}" for p in ports])
    return len(ports) == count and prom.all_up({"replay": 1, "learner": 1, "evaluator": 1, "actor": count})


def _say(started: float, text: str) -> None:
    print(f"compose_check: {time.monotonic() - started:6.1f} s  {text}", flush=True)


def _run(
    prom: Prometheus, project: str, env: dict[str, str], actors_file: Path, actor_range: list[int]
) -> dict[str, float]:
    started = time.monotonic()
    compose(project, env, "up", "-d", "--no-build", "--scale", "actor=1")
    wait_for("every target up (1 actor)", lambda: _actors_up(prom, actors_file, actor_range, 1), 180, every=2)
    up_s = time.monotonic() - started
    _say(started, "every target up with 1 actor")
    wait_for(
        "the first trained weights (version >= 1)",
        lambda: prom.value("inet_learner_policy_version >= 1"),
        180,
    )
    first_weights_s = time.monotonic() - started
    _say(started, "the learner published version 1")
    wait_for("env steps rising", lambda: prom.positive("sum(increase(inet_actor_env_steps_total[10s]))"), 60)
    wait_for("train steps rising", lambda: prom.positive("increase(inet_learner_train_steps_total[10s])"), 60)
    time.sleep(WINDOW)
    env_1 = prom.value(f"sum(rate(inet_actor_env_steps_total[{WINDOW}s]))") or 0.0
    samples_1 = prom.value(f"rate(inet_learner_samples_total[{WINDOW}s])") or 0.0
    version_1 = prom.value("inet_learner_policy_version") or 0.0
    _say(started, f"1 actor: {env_1:.1f} env steps/s, {samples_1:.1f} samples/s; scaling to 2")

    compose(project, env, "up", "-d", "--no-build", "--no-recreate", "--scale", "actor=2")
    wait_for(
        "every target up (2 actors)", lambda: _actors_up(prom, actors_file, actor_range, 2), 180, every=2
    )
    wait_for(
        "both actors stepping",
        lambda: len(prom.query("increase(inet_actor_env_steps_total[10s]) > 0")) == 2 or None,
        90,
    )
    time.sleep(WINDOW)
    env_2 = prom.value(f"sum(rate(inet_actor_env_steps_total[{WINDOW}s]))") or 0.0
    samples_2 = prom.value(f"rate(inet_learner_samples_total[{WINDOW}s])") or 0.0
    version_2 = prom.value("inet_learner_policy_version") or 0.0
    _say(started, f"2 actors: {env_2:.1f} env steps/s, {samples_2:.1f} samples/s")
    assert version_2 > version_1 >= 1, f"weight versions did not advance: {version_1} then {version_2}"
    acting = [value for _, value in prom.query("inet_actor_policy_version")]
    assert len(acting) == 2 and min(acting) >= 1, f"actors act with versions {acting}"
    assert env_1 > 0 and env_2 > 0 and samples_1 > 0 and samples_2 > 0, (env_1, env_2, samples_1, samples_2)

    mcap = volume_folder(project, "eval") / "mcap"
    found = wait_for("an evaluation MCAP in the eval volume", lambda: sorted(mcap.glob("eval-v*.mcap")), 180)
    evaluated = prom.value("inet_evaluator_policy_version")
    assert evaluated is not None and evaluated >= 0, f"inet_evaluator_policy_version {evaluated}"
    _say(
        started, f"versions {version_1:g} -> {version_2:g}, both actors acting, {found[0].name} in the volume"
    )
    return {
        "up_to_targets_s": round(up_s, 1),
        "up_to_first_weights_s": round(first_weights_s, 1),
        "env_steps_per_s_1": round(env_1, 1),
        "env_steps_per_s_2": round(env_2, 1),
        "train_samples_per_s_1": round(samples_1, 1),
        "train_samples_per_s_2": round(samples_2, 1),
        "policy_version": version_2,
    }


def main() -> int:
    """Run the checks, `down -v` always; one JSON line of figures on success."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--image", required=True)
    parser.add_argument("--work", type=Path, required=True, help="a scratch folder")
    parser.add_argument("--project", default="inet-compose-test")
    args = parser.parse_args()
    env = {**os.environ, "INET_IMAGE": args.image}
    started = time.monotonic()
    try:
        figures = check(args.image, args.work, args.project)
    except BaseException:
        print(compose(args.project, env, "logs", "--no-color", "--tail", "40", check=False), file=sys.stderr)
        raise
    finally:
        compose(args.project, env, "down", "-v", "--remove-orphans", "--timeout", "15", check=False)
    figures["compose_test_s"] = round(time.monotonic() - started, 1)
    print(json.dumps({"bench": "compose", "figures": figures}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
