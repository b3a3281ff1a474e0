"""`instructionet up`: router, replay, learner, evaluator and N actors as processes, with live progress."""

from __future__ import annotations

import csv
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

from common.errors import InstructioNetError
from common.wire.signing import make_keys
from services.config import to_argv
from services.launcher.plan import HOST, KEYS, Process, UpConfig, plan
from services.launcher.progress import Progress, scrape
from services.learner.config import LOG
from services.signals import stop_on_signals

STOP_ORDER = ("actor", "evaluator", "learner", "replay", "router")
"""Producers first, so nothing is sent to a service that has already gone; the router last."""


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the servers do: TIME_WAIT is no owner
        try:
            s.bind((HOST, port))
        except OSError:
            return False
    return True


def _check_ports(processes: list[Process], router_port: int) -> None:
    busy = [
        p for p in (router_port, *(p.metrics_port for p in processes if p.metrics_port)) if not _port_free(p)
    ]
    if busy:
        raise InstructioNetError(
            f"port(s) {', '.join(map(str, busy))} on {HOST} are in use: another run is up, "
            "or pick others with --router-port / --metrics-base"
        )


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(encoding="utf-8", errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


class Launcher:
    """Starts the planned processes, watches them, prints progress, and stops them in order."""

    def __init__(self, config: UpConfig, out: IO[str] = sys.stdout) -> None:
        self.config = config
        self.processes = plan(config)
        self.out = out
        self.running: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: list[IO[bytes]] = []

    def _print(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def _start(self, process: Process) -> None:
        process.log.parent.mkdir(parents=True, exist_ok=True)
        log = open(process.log, "ab")  # noqa: SIM115 - kept open for the child's life, closed in stop()
        self._logs.append(log)
        self.running[process.name] = subprocess.Popen(
            [sys.executable, "-m", "cli", *to_argv(process.config)],
            stdout=log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            start_new_session=True,  # Ctrl-C reaches only `up`, which stops the services in order
        )

    def start(self) -> None:
        """The router, once it listens, then every other service; ports.json says where they are."""
        config = self.config
        _check_ports(self.processes, config.router_port)
        config.out.mkdir(parents=True, exist_ok=True)
        router, *others = self.processes
        # Before any process starts: each one reads its key and the run's trusted keys at start.
        make_keys(config.out / KEYS, [p.name for p in others])
        self._start(router)
        deadline = time.monotonic() + 30
        while "listening" not in _tail(router.log, 5):
            if self.running["router"].poll() is not None or time.monotonic() > deadline:
                raise InstructioNetError(f"the router did not start:\n{_tail(router.log)}")
            time.sleep(0.05)
        for process in others:
            self._start(process)
        ports = {
            "router": f"tcp/{HOST}:{config.router_port}",
            "metrics": {p.name: p.metrics_url for p in self.processes if p.metrics_url},
            "pids": {name: p.pid for name, p in self.running.items()},
        }
        (config.out / "ports.json").write_text(json.dumps(ports, indent=2) + "\n", encoding="utf-8")
        self._print(
            f"up: run {config.run!r}, preset {config.preset}, {config.actors} actor(s), "
            f"router {ports['router']}, "
            f"everything under {config.out}/ (signing keys in {KEYS}/)"
        )

    def exited(self) -> list[tuple[str, int]]:
        """Services that have ended (name, status)."""
        return [(name, p.returncode) for name, p in self.running.items() if p.poll() is not None]

    def watch(self, stop: threading.Event, minutes: float | None, every: float = 2.0) -> int:
        """Print progress every `every` s until `stop`, the deadline, or a service dies (then 1)."""
        deadline = None if minutes is None else time.monotonic() + 60 * minutes
        progress = Progress()
        urls = {p.name: p.metrics_url for p in self.processes if p.metrics_url}
        while not stop.wait(every):
            died = self.exited()
            if died:
                for name, status in died:
                    log = next(p.log for p in self.processes if p.name == name)
                    self._print(f"up: {name} exited with status {status}; the end of {log}:\n{_tail(log)}")
                return 1
            now = time.monotonic()
            scrapes = {name: scrape(url) for name, url in urls.items() if url}
            self._print("up: " + progress.line(progress.figures(scrapes), now))
            if deadline is not None and now >= deadline:
                self._print(f"up: {minutes:g} minute(s) are up")
                break
        return 0

    def stop(self, grace: float = 30.0) -> int:
        """SIGTERM the services in STOP_ORDER, each waited for (then killed); 1 if one did not exit 0."""
        status = 0
        roles = {p.name: p.role for p in self.processes}
        for role in STOP_ORDER:
            group = [(n, p) for n, p in self.running.items() if roles[n] == role]
            for _, process in group:
                if process.poll() is None:
                    process.send_signal(signal.SIGTERM)
            for name, process in group:
                try:
                    process.wait(timeout=grace)
                except subprocess.TimeoutExpired:
                    self._print(f"up: {name} did not stop within {grace:g} s; killing it")
                    process.kill()
                    process.wait()
                if process.returncode != 0:
                    status = 1
        for log in self._logs:
            log.close()
        return status

    def _learning(self) -> list[str]:
        """The training loss at the run's first and last publication, and its curve as curve.png."""
        log = self.config.out / "learner" / LOG
        records = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
        trained = [r for r in records if "loss" in r]
        if not trained:
            return ["no training step logged yet (the learner writes learner/log.jsonl at each publication)"]
        from common.train.curve import plot_curve

        curve = self.config.out / "curve.png"
        plot_curve(
            log, curve, title=f"instructionet up, preset {self.config.preset}, {self.config.actors} actor(s)"
        )
        first, last = trained[0], trained[-1]

        def held(record: dict[str, float]) -> str:
            found = [
                f"{h} {record[f'heldout/accuracy/{h}']:.2f}"
                for h in ("mode", "color")
                if f"heldout/accuracy/{h}" in record
            ]
            return f" (held-out accuracy {', '.join(found)})" if found else ""

        return [
            f"training loss: {first['loss']:.3f} at step {first['train_steps']} (v{first['policy_version']})"
            f"{held(first)} -> {last['loss']:.3f} at step {last['train_steps']} (v{last['policy_version']})"
            f"{held(last)}",
            f"curve:       {curve} (from {log})",
        ]

    def summary(self) -> str:
        """The evaluations so far as a table, and where the run's files are."""
        out = self.config.out
        lines = []
        results = out / "eval" / "results.csv"
        if results.exists():
            with open(results, newline="", encoding="utf-8") as handle:
                rows = list(csv.DictReader(handle))
            lines.append(f"evaluations ({len(rows)}), policy alone on the test split:")
            lines.append(f"{'version':>8} {'episodes':>8} {'F1b':>7} {'F1e':>7} {'F1a':>7} {'AED':>7}")
            for row in rows:
                lines.append(
                    f"{row['policy_version']:>8} {row['episodes']:>8} {float(row['f1b']):7.3f} "
                    f"{float(row['f1e']):7.3f} {float(row['f1a']):7.3f} {float(row['aed']):7.3f}"
                )
        else:
            lines.append("no evaluation finished yet (the evaluator writes eval/results.csv)")
        lines += self._learning()
        mcaps = sorted((out / "eval" / "mcap").glob("*.mcap"))
        lines += [
            f"logs:        {out / 'logs'}/ (one per service)",
            f"MCAP:        {len(mcaps)} file(s) in {out / 'eval' / 'mcap'}/"
            + (f", e.g. instructionet episode show {mcaps[-1]} --out strip.png" if mcaps else ""),
            f"results:     {results}",
            f"checkpoint:  {out / 'learner'}/",
            f"metrics:     {out / 'ports.json'} (while up: "
            + ", ".join(f"{p.name} {p.metrics_url}" for p in self.processes if p.metrics_url)
            + ")",
        ]
        return "\n".join(lines)


def up(config: UpConfig, minutes: float | None = None, out: IO[str] = sys.stdout) -> int:
    """Run everything until Ctrl-C, SIGTERM or `minutes`; 0 when it all started and stopped cleanly."""
    launcher = Launcher(config, out)
    stop, restore_signals = stop_on_signals()
    status = 1
    try:
        launcher.start()
        status = launcher.watch(stop, minutes)
    finally:
        print("up: stopping", file=out, flush=True)
        status = max(status, launcher.stop())
        restore_signals()
    print(launcher.summary(), file=out, flush=True)
    return status
