"""Debian's Prometheus for the deploy tests: a config made from deploy/'s, the process, its HTTP API."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import time
import urllib.parse
import urllib.request
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml

ROOT = Path(__file__).resolve().parents[2]
HOST_CONFIG = ROOT / "deploy" / "prometheus" / "prometheus.host.yml"
T = TypeVar("T")


def host_config(targets: Mapping[str, list[str]], actors_file: Path, interval: str = "1s") -> dict[str, Any]:
    """deploy/'s host config with the given targets per job, actors from `actors_file`, a short interval.

    Every job of the file must be given targets (a job added to the file and not here is a test to
    extend); the actor job keeps its file discovery, pointed at `actors_file`.
    """
    config = yaml.safe_load(HOST_CONFIG.read_text(encoding="utf-8"))
    config["global"] |= {"scrape_interval": interval, "evaluation_interval": interval}
    jobs = {job["job_name"]: job for job in config["scrape_configs"]}
    assert set(jobs) == set(targets) | {"actor"}, f"jobs in {HOST_CONFIG.name}: {sorted(jobs)}"
    for name, hosts in targets.items():
        jobs[name]["static_configs"] = [{"targets": hosts}]
    jobs["actor"]["file_sd_configs"] = [{"files": [str(actors_file)], "refresh_interval": interval}]
    return config


def write_targets(path: Path, hosts: list[str]) -> None:
    """A file_sd targets file; written whole and renamed, so Prometheus never reads half of one."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps([{"targets": hosts}]), encoding="utf-8")
    tmp.replace(path)


def _free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_ports(count: int, start: int = 21000) -> list[int]:
    """`count` consecutive free loopback ports from `start` on (a service range must be one run)."""
    for port in range(start, 60000 - count, count):
        if all(_free(p) for p in range(port, port + count)):
            return list(range(port, port + count))
    raise RuntimeError("no free run of loopback ports")


def wait_for(what: str, check: Callable[[], T | None], timeout: float, every: float = 1.0) -> T:
    """Poll `check` until it returns something other than None/False; AssertionError naming `what`."""
    deadline = time.monotonic() + timeout
    while True:
        found = check()
        if found is not None and found is not False:
            return found
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(every)


class Prometheus:
    """A `prometheus` process on 127.0.0.1:port with `config`, its data in `folder`; stop() ends it."""

    def __init__(self, config: dict[str, Any], folder: Path, port: int) -> None:
        binary = shutil.which("prometheus")
        if binary is None:
            raise FileNotFoundError("no prometheus binary (scripts/setup_system.sh installs Debian's)")
        folder.mkdir(parents=True, exist_ok=True)
        self.config_file = folder / "prometheus.yml"
        self.config_file.write_text(yaml.safe_dump(config), encoding="utf-8")
        self.url = f"http://127.0.0.1:{port}"
        self.log = folder / "prometheus.log"
        with self.log.open("wb") as log:
            self.process = subprocess.Popen(
                [
                    binary,
                    f"--config.file={self.config_file}",
                    f"--storage.tsdb.path={folder / 'data'}",
                    f"--web.listen-address=127.0.0.1:{port}",
                ],
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        wait_for("prometheus to answer", self.ready, 30, every=0.2)

    def ready(self) -> bool:
        """Its /-/ready answers 200."""
        if self.process.poll() is not None:
            raise AssertionError(f"prometheus exited {self.process.returncode}:\n{self.log.read_text()}")
        try:
            with urllib.request.urlopen(f"{self.url}/-/ready", timeout=2) as response:
                return bool(response.status == 200)
        except OSError:
            return False

    def _get(self, path: str, **params: str) -> Any:
        url = f"{self.url}{path}?{urllib.parse.urlencode(params)}"
        with urllib.request.urlopen(url, timeout=10) as response:
            body = json.load(response)
        assert body["status"] == "success", body
        return body["data"]

    def targets(self) -> list[dict[str, Any]]:
        """The active targets: job, instance, health ("up"), lastError."""
        return [
            {"job": t["labels"]["job"], "instance": t["labels"]["instance"], **t}
            for t in self._get("/api/v1/targets", state="active")["activeTargets"]
        ]

    def all_up(self, jobs: Mapping[str, int]) -> list[dict[str, Any]] | None:
        """The targets, when every job has its count of targets and all are up; else None."""
        found = self.targets()
        counts = {job: sum(1 for t in found if t["job"] == job) for job in jobs}
        if counts != dict(jobs) or any(t["health"] != "up" for t in found):
            return None
        return found

    def query(self, expr: str) -> list[tuple[dict[str, str], float]]:
        """An instant query: (labels, value) per series."""
        data = self._get("/api/v1/query", query=expr)
        return [(r["metric"], float(r["value"][1])) for r in data["result"]]

    def value(self, expr: str) -> float | None:
        """The single value of an instant query (None when it has no series)."""
        found = self.query(expr)
        assert len(found) <= 1, f"{expr} has {len(found)} series"
        return found[0][1] if found else None

    def positive(self, expr: str) -> float | None:
        """The single value of `expr` when it is above 0, else None (to wait on with wait_for)."""
        found = self.value(expr)
        return found if found is not None and found > 0 else None

    def stop(self) -> None:
        """Terminate it and wait (kill after 10 s)."""
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
