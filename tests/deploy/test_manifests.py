"""Every YAML file in deploy/ parses, and what the manifests run is what the code accepts.

Each `instructionet` command line in deploy/k8s and the compose files is parsed with the real argparse
parser; ports, paths, images, Services, volumes and mounts are checked against those parsed flags, the
training presets and the zenoh config templates.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from cli import build_parser
from cli.args import connect_endpoints
from common.train.config import train_preset

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
K8S = DEPLOY / "k8s"
ZENOH = DEPLOY / "zenoh"
TLS_DIR = "/etc/instructionet/tls"
"""Where the zenoh templates expect their certificates (tests/deploy/test_secure_bus.py uses them)."""
ZENOH_DIR = "/etc/instructionet/zenoh"
"""Where the pods mount the inet-zenoh ConfigMap made from deploy/zenoh/*.json5."""
IMAGE = "instructionet"
SERVICES = ("router", "replay", "learner", "actor", "evaluator")

YAML_FILES = sorted(
    p
    for p in DEPLOY.rglob("*")
    if p.suffix in (".yaml", ".yml") and "wheels" not in p.relative_to(DEPLOY).parts
)


def _load(path: Path) -> list[dict[str, Any]]:
    return [d for d in yaml.safe_load_all(path.read_text(encoding="utf-8")) if d is not None]


def _k8s_docs() -> list[dict[str, Any]]:
    return [d for p in sorted(K8S.glob("*.yaml")) if p.name != "kustomization.yaml" for d in _load(p)]


DOCS = _k8s_docs()


def _of_kind(*kinds: str) -> list[dict[str, Any]]:
    return [d for d in DOCS if d["kind"] in kinds]


def _workloads() -> Iterator[tuple[dict[str, Any], dict[str, Any]]]:
    """(workload, container) for every container of every Deployment and StatefulSet."""
    for workload in _of_kind("Deployment", "StatefulSet"):
        for container in workload["spec"]["template"]["spec"]["containers"]:
            yield workload, container


def parse(argv: list[str]) -> argparse.Namespace:
    """`instructionet ARGV` through the real parser; a flag it refuses fails the test with its message."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            return build_parser().parse_args(argv)
    except SystemExit:
        pytest.fail(f"`instructionet {shlex.join(argv)}` is refused: {err.getvalue().strip()}")


def _component(workload: dict[str, Any]) -> str:
    return str(workload["spec"]["template"]["metadata"]["labels"]["app.kubernetes.io/component"])


def _by_component() -> dict[str, tuple[dict[str, Any], dict[str, Any], argparse.Namespace]]:
    found = {}
    for workload, container in _workloads():
        found[_component(workload)] = (workload, container, parse(container["args"]))
    return found


def _ports(container: dict[str, Any]) -> dict[str, int]:
    return {p["name"]: int(p["containerPort"]) for p in container.get("ports", [])}


def _mounts(workload: dict[str, Any], container: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each mount path -> the volume mounted there (a volumeClaimTemplate as {"claimTemplate": name})."""
    spec = workload["spec"]
    volumes = {v["name"]: v for v in spec["template"]["spec"].get("volumes", [])}
    volumes |= {
        t["metadata"]["name"]: {"claimTemplate": t["metadata"]["name"]}
        for t in spec.get("volumeClaimTemplates", [])
    }
    return {m["mountPath"]: volumes[m["name"]] for m in container.get("volumeMounts", [])}


@pytest.mark.parametrize("path", YAML_FILES, ids=[str(p.relative_to(DEPLOY)) for p in YAML_FILES])
def test_every_yaml_file_parses(path: Path) -> None:
    docs = _load(path)
    assert docs and all(isinstance(d, dict) for d in docs), path


def test_the_kustomization_lists_every_manifest() -> None:
    (kustomization,) = _load(K8S / "kustomization.yaml")
    assert sorted(kustomization["resources"]) == sorted(
        p.name for p in K8S.glob("*.yaml") if p.name != "kustomization.yaml"
    )
    for doc in DOCS:
        assert {"apiVersion", "kind", "metadata"} <= doc.keys() and doc["metadata"]["name"], doc


def test_every_service_runs_once_with_a_command_the_cli_accepts() -> None:
    components = [_component(w) for w, _ in _workloads()]
    assert sorted(components) == sorted(SERVICES)
    for workload, container in _workloads():
        args = container["args"]
        assert args[0] == _component(workload) == container["name"], args
        assert container["image"].split(":")[0] == IMAGE, container["image"]
        parse(args)
        selector = workload["spec"]["selector"]["matchLabels"]
        assert selector.items() <= workload["spec"]["template"]["metadata"]["labels"].items()


def test_metrics_ports_are_the_flags_the_annotations_and_the_container_ports() -> None:
    for name, (workload, container, args) in _by_component().items():
        if name == "router":
            continue
        annotations = workload["spec"]["template"]["metadata"]["annotations"]
        assert annotations["prometheus.io/scrape"] == "true"
        assert annotations["prometheus.io/path"] == "/metrics"
        assert int(annotations["prometheus.io/port"]) == args.metrics_port == _ports(container)["metrics"]
        assert args.metrics_addr == "0.0.0.0", f"{name}: /metrics must be reachable from outside its pod"
        default = parse([name, "--dir", "d"] if name != "actor" else [name]).metrics_port
        assert args.metrics_port == default, f"{name}: {args.metrics_port} is not its default {default}"


def test_every_pod_finds_the_router_through_its_service(monkeypatch: pytest.MonkeyPatch) -> None:
    workload, container, args = _by_component()["router"]
    (listen,) = args.listen
    match = re.fullmatch(r"tcp/([^:]+):(\d+)", listen)
    assert match, listen
    host, port = match.groups()
    assert host == "0.0.0.0" and int(port) == _ports(container)["zenoh"]
    routers = [
        s for s in _of_kind("Service") if s["spec"]["selector"].get("app.kubernetes.io/component") == "router"
    ]
    assert {s["metadata"]["name"] for s in routers} >= {"router"}
    for service in routers:
        assert [p["targetPort"] for p in service["spec"]["ports"]] == ["zenoh"]
    (bus,) = [c for c in _of_kind("ConfigMap") if c["metadata"]["name"] == "inet-bus"]
    monkeypatch.setenv("INET_CONNECT", bus["data"]["INET_CONNECT"])
    (endpoint,) = connect_endpoints(argparse.Namespace(connect=None))
    (service,) = [s for s in routers if s["metadata"]["name"] == "router"]
    assert endpoint == f"tcp/{service['metadata']['name']}:{service['spec']['ports'][0]['port']}"
    for other, (_, c, a) in _by_component().items():
        if other != "router":
            assert {"configMapRef": {"name": "inet-bus"}} in c["envFrom"], other
            assert a.connect is None, f"{other}: the router comes from inet-bus, not --connect"


def test_services_select_pods_and_name_their_ports() -> None:
    pods = {_component(w): (w, c) for w, c in _workloads()}
    for service in _of_kind("Service"):
        (component,) = service["spec"]["selector"].values()
        workload, container = pods[component]
        for port in service["spec"]["ports"]:
            assert port["targetPort"] in _ports(container), service["metadata"]["name"]
    for workload in _of_kind("StatefulSet"):
        assert workload["spec"]["serviceName"] in {s["metadata"]["name"] for s in _of_kind("Service")}


def test_data_folders_are_persistent_volumes() -> None:
    claims = {c["metadata"]["name"] for c in _of_kind("PersistentVolumeClaim")}
    components = _by_component()
    for name in ("replay", "learner", "evaluator"):
        workload, container, args = components[name]
        mounts = _mounts(workload, container)
        assert str(args.dir) in mounts, f"{name}: --dir {args.dir} is not a mount"
        volume = mounts[str(args.dir)]
        assert "claimTemplate" in volume or volume["persistentVolumeClaim"]["claimName"] in claims, name
    workload, _, _ = components["replay"]
    assert workload["kind"] == "StatefulSet" and workload["spec"]["volumeClaimTemplates"]


def test_the_learner_gets_a_gpu_and_the_cuda_image() -> None:
    workload, container, args = _by_component()["learner"]
    assert int(container["resources"]["limits"]["nvidia.com/gpu"]) >= 1
    assert args.device == "cuda" and container["image"] == f"{IMAGE}:cuda"
    assert workload["spec"]["replicas"] == 1 and workload["spec"]["strategy"]["type"] == "Recreate"


def test_actors_scale_and_every_service_uses_the_learners_preset() -> None:
    components = _by_component()
    workload, _, _ = components["actor"]
    assert workload["kind"] == "Deployment" and workload["spec"]["replicas"] >= 2
    preset = components["learner"][2].preset
    config = train_preset(preset)
    for name in ("actor", "evaluator"):
        assert components[name][2].preset == preset, name
    replay = components["replay"][2]
    assert replay.capacity == config.replay_size
    assert replay.samples_per_insert == config.samples_per_insert


def test_tls_mounts_are_where_the_zenoh_templates_look() -> None:
    templates = {p.name for p in ZENOH.glob("*.json5")}
    for text in (p.read_text(encoding="utf-8") for p in ZENOH.glob("*.json5")):
        assert all(path.startswith(TLS_DIR + "/") for path in re.findall(r'"(/etc/[^"]+)"', text))
    for workload, container in _workloads():
        name = _component(workload)
        mounts = _mounts(workload, container)
        assert mounts[TLS_DIR]["secret"] == {"secretName": f"inet-tls-{name}", "optional": True}
        assert mounts[ZENOH_DIR]["configMap"] == {"name": "inet-zenoh", "optional": True}
    mentioned = {
        m for p in [*K8S.glob("*.yaml"), DEPLOY / "README.md"] if p.exists()
        for m in re.findall(re.escape(ZENOH_DIR) + r"/([\w.-]+)", p.read_text(encoding="utf-8"))
    }  # fmt: skip
    assert mentioned and mentioned <= templates, mentioned - templates


def _interpolated(value: Any) -> Any:
    """`value` with compose's ${NAME:-default}, ${NAME-default} and ${NAME} read in an empty environment."""
    if isinstance(value, str):
        value = re.sub(r"\$\{\w+(?::?-([^}]*))?\}", lambda m: m.group(1) or "", value)
        return value.replace("$$", "$")
    if isinstance(value, list):
        return [_interpolated(v) for v in value]
    if isinstance(value, dict):
        return {k: _interpolated(v) for k, v in value.items()}
    return value


def _compose_files() -> dict[str, dict[str, dict[str, Any]]]:
    """Each compose file's services; an override (compose.X.yaml) is laid over compose.yaml, as in compose."""
    base = DEPLOY / "compose.yaml"
    loaded = {p.name: _interpolated(_load(p)[0]).get("services") or {} for p in DEPLOY.glob("compose*.yaml")}
    merged = {}
    for name, services in loaded.items():
        under = {} if name == base.name else loaded.get(base.name, {})
        merged[name] = {k: {**under.get(k, {}), **v} for k, v in {**under, **services}.items()}
    return merged


def _runs_instructionet(service: dict[str, Any]) -> bool:
    return "command" in service and str(service.get("image", "")).split(":")[0] == IMAGE


def _argv(service: dict[str, Any]) -> list[str]:
    command = service["command"]
    return shlex.split(command) if isinstance(command, str) else [str(c) for c in command]


def _port(endpoint: str) -> tuple[str, int]:
    match = re.fullmatch(r"tcp/([^:]+):(\d+)", endpoint)
    assert match, endpoint
    return match.group(1), int(match.group(2))


def test_compose_commands_are_accepted_and_their_folders_are_volumes() -> None:
    files = _compose_files()
    assert "compose.yaml" in files
    for file, services in files.items():
        ours = {name: service for name, service in services.items() if _runs_instructionet(service)}
        assert set(ours) == set(SERVICES), f"{file}: {sorted(ours)}"
        router = parse(_argv(ours["router"]))
        (listen_host, listen_port) = _port(router.listen[0])
        for name, service in ours.items():
            argv = _argv(service)
            assert argv[0] == name, f"{file} {name}: {argv}"
            args = parse(argv)
            folder = getattr(args, "dir", None)
            if folder is not None:
                targets = [v.split(":")[1] if isinstance(v, str) else v["target"] for v in service["volumes"]]
                assert str(folder) in targets, f"{file} {name}: --dir {folder} is not a volume ({targets})"
            if name != "router":
                host, port = _port(service["environment"]["INET_CONNECT"])
                assert port == listen_port, (
                    f"{file} {name}: INET_CONNECT port {port}, router on {listen_port}"
                )
                assert host in (
                    "router",
                    listen_host,
                ), f"{file} {name}: INET_CONNECT host {host} is not the router"


def test_k8s_images_are_the_images_compose_builds() -> None:
    built = {
        str(s["image"]) for services in _compose_files().values() for s in services.values() if "image" in s
    }
    ours = {image for image in built if image.split(":")[0] == IMAGE}
    assert f"{IMAGE}:latest" in ours
    for _, container in _workloads():
        image = container["image"]
        # The CUDA variant is the same Dockerfile with torch's CUDA build (deploy/README.md).
        assert image in ours or image == f"{IMAGE}:cuda", image
