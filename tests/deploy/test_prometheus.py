"""Debian's Prometheus against a short `instructionet up`: every service up, env and train steps rising."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from urllib.parse import urlparse

import pytest

from tests.deploy.prom import Prometheus, free_ports, host_config, wait_for, write_targets
from tests.helpers import command, stop

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("prometheus") is None, reason="no prometheus (scripts/setup_system.sh)"),
]


def _hosts(ports: dict, prefix: str) -> list[str]:
    """host:port of every /metrics URL in ports.json whose service name starts with `prefix`."""
    return [urlparse(url).netloc for name, url in ports["metrics"].items() if name.startswith(prefix)]


def test_prometheus_scrapes_every_service_and_sees_env_and_train_steps(tmp_path: Path) -> None:
    router, metrics_base, _, _, _, prom_port = free_ports(6)
    out = tmp_path / "run"
    up = command(
        "up", "--preset", "rc2-cpu", "--actors", "1", "--envs", "2", "--out", str(out), "--run", "prom",
        "--router-port", str(router), "--metrics-base", str(metrics_base), "--samples-per-insert", "0",
        "--min-size", "64", "--publish-every", "5", "--eval-every", "1000", "--eval-episodes", "1",
        "--minutes", "3",
    )  # fmt: skip
    prom = None
    try:
        ports_file = out / "ports.json"
        wait_for("up's ports.json", lambda: ports_file.is_file() or (up.poll() is not None and None), 60, 0.2)
        assert up.poll() is None, up.communicate()[0]
        ports = json.loads(ports_file.read_text(encoding="utf-8"))
        targets = {job: _hosts(ports, job) for job in ("replay", "learner", "evaluator")}
        actors = tmp_path / "actors.json"
        write_targets(actors, _hosts(ports, "actor"))
        assert all(len(hosts) == 1 for hosts in targets.values()), ports
        prom = Prometheus(host_config(targets, actors), tmp_path / "prometheus", prom_port)
        jobs = {"replay": 1, "learner": 1, "evaluator": 1, "actor": 1}
        wait_for("every service's target up", lambda: prom.all_up(jobs), 40)
        for counter in ("inet_actor_env_steps_total", "inet_learner_train_steps_total"):
            wait_for(f"rate({counter}) > 0", lambda c=counter: prom.positive(f"sum(rate({c}[5s]))"), 40)
    finally:
        if prom is not None:
            prom.stop()
        stop(up)
