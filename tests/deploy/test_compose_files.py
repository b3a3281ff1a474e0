"""deploy/'s compose, Prometheus and Grafana files against the code: metrics, ports, commands, promtool."""

from __future__ import annotations

import importlib
import inspect
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml
from prometheus_client import CollectorRegistry, ProcessCollector

from cli import build_parser
from common.wire.metered import BusMetrics

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
COMPOSE = DEPLOY / "compose.yaml"
HOST = DEPLOY / "compose.host.yaml"
DASHBOARD = DEPLOY / "grafana" / "dashboards" / "instructionet.json"
SERVICES = ("replay", "learner", "evaluator", "actor")
DEFAULT_PORTS = {"replay": 9102, "learner": 9103, "evaluator": 9104, "actor": 9105}
_SUFFIXES = {
    "counter": ("_total",),
    "gauge": ("",),
    "histogram": ("_bucket", "_sum", "_count"),
    "summary": ("", "_sum", "_count"),
    "info": ("_info",),
}


def _metrics_classes() -> dict[str, type]:
    """Every service's metrics class, found in services/<svc>/metrics.py (a new service is picked up)."""
    found = {}
    for path in sorted((ROOT / "services").glob("*/metrics.py")):
        module = importlib.import_module(f"services.{path.parent.name}.metrics")
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if cls.__module__ == module.__name__ and name.endswith("Metrics"):
                found[path.parent.name] = cls
    return found


def exported_names() -> set[str]:
    """The series names the services really export: each metrics class and the bus, in fresh registries."""
    registry = CollectorRegistry()
    ProcessCollector(registry=registry)  # common.telemetry.metrics.serve adds it to every service's
    BusMetrics(registry)
    for cls in _metrics_classes().values():
        cls(registry=registry)
    return {family.name + suffix for family in registry.collect() for suffix in _SUFFIXES[family.type]}


def _load(path: Path) -> Any:
    return yaml.safe_load(path.read_text(encoding="utf-8"))


def _substitute(text: str) -> str:
    """Compose's ${VAR:-default} with its default (what runs when the variable is not set)."""
    return re.sub(r"\$\{\w+:-([^}]*)\}", r"\1", text)


def _merged() -> dict[str, dict[str, Any]]:
    """compose.yaml's services with compose.host.yaml's keys laid over them (as docker-compose does)."""
    base, host = _load(COMPOSE)["services"], _load(HOST)["services"]
    return {name: {**service, **host.get(name, {})} for name, service in base.items()}


def test_every_service_has_its_metrics_class() -> None:
    assert set(_metrics_classes()) >= set(SERVICES)


def test_every_dashboard_query_names_an_exported_metric() -> None:
    exported = exported_names()
    dashboard = json.loads(DASHBOARD.read_text(encoding="utf-8"))
    used = set()
    for panel in dashboard["panels"]:
        assert panel["targets"], f"panel {panel['title']!r} has no query"
        for target in panel["targets"]:
            names = set(re.findall(r"\b(?:inet|process)_[a-z0-9_]+\b", target["expr"]))
            unknown = names - exported
            assert not unknown, f"panel {panel['title']!r} queries {sorted(unknown)}, not exported"
            used |= names
    # What the dashboard must show (issue 10): the funnel, losses, rates, lag, latency, scores, actors, bus.
    assert used >= {
        "inet_actor_env_steps_total",
        "inet_replay_inserts_total",
        "inet_learner_samples_total",
        "inet_learner_loss",
        "inet_learner_heldout_accuracy",
        "inet_replay_samples_per_insert",
        "inet_replay_size",
        "inet_learner_policy_lag_versions",
        "inet_actor_expert_seconds_bucket",
        "inet_evaluator_score",
        "inet_evaluator_policy_version",
        "inet_actors_alive",
        "inet_bus_sent_bytes_total",
        "inet_bus_received_bytes_total",
        "process_cpu_seconds_total",
    }
    assert len({p["id"] for p in dashboard["panels"]}) == len(dashboard["panels"])


def test_dashboard_and_datasource_are_provisioned_where_compose_mounts_them() -> None:
    provisioning = DEPLOY / "grafana" / "provisioning"
    (source,) = _load(provisioning / "datasources" / "prometheus.yaml")["datasources"]
    dashboard = json.loads(DASHBOARD.read_text(encoding="utf-8"))
    uids = {p["datasource"]["uid"] for p in dashboard["panels"]}
    uids |= {t["datasource"]["uid"] for p in dashboard["panels"] for t in p["targets"]}
    assert uids == {source["uid"]} and source["type"] == "prometheus"
    services = _load(COMPOSE)["services"]
    prometheus_port = services["prometheus"]["ports"][0].split(":")[-1]
    assert source["url"] == f"http://prometheus:{prometheus_port}"
    (provider,) = _load(provisioning / "dashboards" / "instructionet.yaml")["providers"]
    mounts = dict(volume.split(":")[:2] for volume in services["grafana"]["volumes"])
    assert mounts["./grafana/dashboards"] == provider["options"]["path"]
    assert mounts["./grafana/provisioning"] == "/etc/grafana/provisioning"


def test_prometheus_scrapes_every_service_at_its_compose_name_and_port() -> None:
    jobs = {j["job_name"]: j for j in _load(DEPLOY / "prometheus" / "prometheus.yml")["scrape_configs"]}
    for service in ("replay", "learner", "evaluator"):
        assert jobs[service]["static_configs"] == [{"targets": [f"{service}:{DEFAULT_PORTS[service]}"]}]
    (actors,) = jobs["actor"]["dns_sd_configs"]
    assert actors["names"] == ["actor"] and actors["port"] == DEFAULT_PORTS["actor"]
    host = {j["job_name"]: j for j in _load(DEPLOY / "prometheus" / "prometheus.host.yml")["scrape_configs"]}
    for service in ("replay", "learner", "evaluator"):
        assert host[service]["static_configs"] == [{"targets": [f"127.0.0.1:{DEFAULT_PORTS[service]}"]}]
    (files,) = host["actor"]["file_sd_configs"]
    (group,) = json.loads((DEPLOY / "prometheus" / files["files"][0]).read_text(encoding="utf-8"))
    assert group["targets"] == [f"127.0.0.1:{DEFAULT_PORTS['actor']}"]


@pytest.mark.parametrize("merged", [False, True], ids=["bridge", "host"])
def test_every_compose_command_parses_with_the_real_cli(merged: bool) -> None:
    services = _merged() if merged else _load(COMPOSE)["services"]
    parser = build_parser()
    ours = {name: s["command"] for name, s in services.items() if name not in ("prometheus", "grafana")}
    assert set(ours) == {"router", *SERVICES}
    for name, command in ours.items():
        argv = [_substitute(str(arg)) for arg in command]
        args = parser.parse_args(argv)
        assert args.command == name
        if name != "router":
            assert args.metrics_addr == ("127.0.0.1" if merged else "0.0.0.0")
            assert args.run == "default"
        if merged and name in ("replay", "learner", "evaluator"):
            assert args.metrics_port == DEFAULT_PORTS[name]
    # Scaled actors: no fixed name, no published port (compose would refuse the second replica).
    assert "container_name" not in services["actor"] and "ports" not in services["actor"]
    if merged:
        assert all(s.get("network_mode") == "host" for n, s in services.items() if n in ours)
        assert {n for n, s in services.items() if s.get("profiles")} == {"prometheus", "grafana"}


def test_the_services_reach_the_router_by_name_or_on_loopback() -> None:
    base, merged = _load(COMPOSE)["services"], _merged()
    for service in SERVICES:
        assert base[service]["environment"]["INET_CONNECT"] == "tcp/router:7447"
        connect = _load(HOST)["services"][service]["environment"]["INET_CONNECT"]
        assert _substitute(connect) == "tcp/127.0.0.1:7447"
    assert merged["router"]["command"] == ["router", "--listen=tcp/127.0.0.1:${INET_ROUTER_PORT:-7447}"]


_NO_COMPOSE = shutil.which("docker-compose") is None


@pytest.mark.skipif(_NO_COMPOSE, reason="no docker-compose (scripts/setup_system.sh)")
@pytest.mark.parametrize("override", [None, *sorted(p.name for p in DEPLOY.glob("compose.*.yaml"))])
def test_docker_compose_accepts_the_file_and_each_override(override: str | None) -> None:
    files = ["-f", str(COMPOSE)] + (["-f", str(DEPLOY / override)] if override else [])
    run = subprocess.run(["docker-compose", *files, "config", "-q"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def _prometheus_configs() -> list[Path]:
    """Every single-document YAML file under deploy/ (not the wheels) with scrape_configs at the top."""
    found = []
    for path in sorted(DEPLOY.rglob("*.y*ml")):
        if path.relative_to(DEPLOY).parts[0].startswith("wheels"):
            continue
        documents = list(yaml.safe_load_all(path.read_text(encoding="utf-8")))
        if len(documents) == 1 and isinstance(documents[0], dict) and "scrape_configs" in documents[0]:
            found.append(path)
    return found


def test_the_prometheus_configs_are_found() -> None:
    assert {p.name for p in _prometheus_configs()} >= {"prometheus.yml", "prometheus.host.yml"}


@pytest.mark.skipif(shutil.which("promtool") is None, reason="no promtool (scripts/setup_system.sh)")
@pytest.mark.parametrize("path", _prometheus_configs(), ids=lambda p: str(p.relative_to(DEPLOY)))
def test_promtool_accepts_every_prometheus_config(path: Path) -> None:
    run = subprocess.run(["promtool", "check", "config", str(path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stdout + run.stderr


def test_every_service_signs_with_its_own_secret_and_trusts_the_run_keys() -> None:
    base, host = _load(COMPOSE), _load(HOST)
    assert set(base["secrets"]) == {"trusted_keys", *(f"{svc}_key" for svc in SERVICES)}
    for svc in SERVICES:
        service = base["services"][svc]
        assert service["secrets"] == ["trusted_keys", f"{svc}_key"]
        assert service["environment"]["INET_TRUSTED_KEYS"] == "/run/secrets/trusted_keys"
        for commands in (service["command"], host["services"][svc]["command"]):
            assert f"--signing-key=/run/secrets/{svc}_key" in commands
