"""The shipped zenoh configs (deploy/zenoh/) for real: TLS, mutual TLS, access control by certificate name.

Certificates come from scripts/make_certs.sh in the test; the templates are used as shipped, with only
their placeholder folder replaced. The router, the replay and the actor are the real commands.
"""

from __future__ import annotations

import re
import subprocess
import threading
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
from prometheus_client.parser import text_string_to_metric_families

from common.wire import topics
from common.wire.codec import decode, encode
from common.wire.messages import SampleBatch, SampleRequest
from common.wire.zenoh_bus import ZenohBus, zenoh_config
from services.router.main import router_config
from tests.helpers import command, fails, first_line, free_port, stop

ROOT = Path(__file__).resolve().parents[2]
ZENOH = ROOT / "deploy" / "zenoh"
MAKE_CERTS = ROOT / "scripts" / "make_certs.sh"
PLACEHOLDER = "/etc/instructionet/tls/"
"""The folder every template names for its certificates (deploy/k8s mounts its Secrets there)."""
RUN = "secure"
ROLES = ("actor", "replay", "learner", "evaluator")
CORE_CONNECT = '// connect: { endpoints: ["tls/CORE-ROUTER-HOST:7447"] },'
"""The commented-out line a rack router's copy of router-mtls-acl.json5 turns on."""


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Our CA with the router (for 127.0.0.1) and one certificate per role, and another CA's `actor`."""
    root = tmp_path_factory.mktemp("certs")
    ours, other = root / "ours", root / "other"
    for folder, names in (
        (ours, ["router=DNS:localhost,IP:127.0.0.1", "rack:router=IP:127.0.0.1", *ROLES, "stranger"]),
        (other, ["actor"]),
    ):
        subprocess.run(["bash", str(MAKE_CERTS), str(folder), *names], check=True, capture_output=True)
    return ours, other


def render(template: str, folder: Path, out: Path, cert: str | None = None, **replace: str) -> Path:
    """`template` with its placeholder folder pointing at `folder` (and client.* at `cert`.*)."""
    text = (ZENOH / template).read_text(encoding="utf-8")
    if cert is not None:
        text = text.replace(f"{PLACEHOLDER}client.", f"{PLACEHOLDER}{cert}.")
    for old, new in replace.items():
        assert old in text, f"{template} has no {old!r}"
        text = text.replace(old, new)
    path = out / f"{Path(template).stem}-{cert or 'router'}-{folder.name}-{len(list(out.iterdir()))}.json5"
    path.write_text(text.replace(PLACEHOLDER, f"{folder}/"), encoding="utf-8")
    return path


@pytest.fixture
def processes() -> Iterator[list[subprocess.Popen[str]]]:
    """Processes the test starts; whatever is still running at the end is killed."""
    started: list[subprocess.Popen[str]] = []
    yield started
    for process in started:
        if process.poll() is None:
            process.kill()
            process.wait()


def start_router(
    config: Path | None, processes: list[subprocess.Popen[str]], scheme: str = "tls"
) -> tuple[str, int]:
    port = free_port()
    options = [] if config is None else ["--config", str(config)]
    router = command("router", *options, "--listen", f"{scheme}/127.0.0.1:{port}")
    processes.append(router)
    assert router.stdout is not None
    line = router.stdout.readline()
    assert "listening on" in line, line + router.stdout.read()
    return f"{scheme}/127.0.0.1:{port}", port


def refused(connect: list[str], config: Path | None = None) -> bool:
    """True when a client session cannot be opened at all."""
    try:
        ZenohBus(connect=connect, config_file=config).close()
    except zenoh.ZError:
        return True
    return False


class Inbox:
    """What a subscription received, with a wait for a given payload."""

    def __init__(self) -> None:
        self.payloads: list[bytes] = []
        self._changed = threading.Condition()

    def __call__(self, key: str, payload: bytes) -> None:
        with self._changed:
            self.payloads.append(payload)
            self._changed.notify_all()

    def wait_for(self, payload: bytes, timeout: float = 10.0) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: payload in self.payloads, timeout)


def wait_matched(bus: ZenohBus, key: str) -> None:
    deadline = time.monotonic() + 10
    while not bus.matched(key):
        assert time.monotonic() < deadline, f"no subscriber for {key}"
        time.sleep(0.05)


def counter(port: int, name: str, **labels: str) -> float:
    """The value of counter `name` (with `labels`) on 127.0.0.1:port/metrics; 0 while absent."""
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/metrics", timeout=5) as response:
        text = response.read().decode()
    found = [
        s.value
        for f in text_string_to_metric_families(text)
        for s in f.samples
        if s.name == f"{name}_total" and s.labels == labels
    ]
    return found[0] if found else 0.0


def test_make_certs_writes_v3_certificates_of_one_ca_and_refuses_bad_names(
    certs: tuple[Path, Path], tmp_path: Path
) -> None:
    ours, other = certs

    def openssl(*args: str | Path) -> str:
        return subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True, text=True).stdout

    for name, cn in (("actor", "actor"), ("rack", "router")):
        text = openssl("x509", "-in", ours / f"{name}.crt", "-noout", "-text")
        assert "Version: 3" in text and "TLS Web Client Authentication" in text, text
        assert f"CN = {cn}" in openssl("x509", "-in", ours / f"{name}.crt", "-noout", "-subject")
        assert (ours / f"{name}.key").stat().st_mode & 0o077 == 0
    assert "OK" in openssl("verify", "-CAfile", ours / "ca.crt", ours / "actor.crt", ours / "router.crt")
    with pytest.raises(subprocess.CalledProcessError):
        openssl("verify", "-CAfile", ours / "ca.crt", other / "actor.crt")
    done = subprocess.run(
        ["bash", str(MAKE_CERTS), str(tmp_path / "x"), "bad name"], capture_output=True, text=True
    )
    assert done.returncode == 2 and "must be letters" in done.stderr and not (tmp_path / "x").exists()


def test_every_template_is_a_usable_zenoh_config() -> None:
    templates = sorted(ZENOH.glob("*.json5"))
    assert {t.name for t in templates} >= {
        "router-tls.json5",
        "router-mtls-acl.json5",
        "client-tls.json5",
        "client-mtls.json5",
        "router-rack.json5",
    }
    for template in templates:
        text = template.read_text(encoding="utf-8")
        assert "tls: {" not in text or PLACEHOLDER in text, (
            f"{template.name}: certificates not under {PLACEHOLDER}"
        )
        if template.name.startswith("router-"):
            router_config(["tls/127.0.0.1:7447"], template)
        else:
            zenoh_config(mode="client", connect=["tls/127.0.0.1:7447"], config_file=template)


@pytest.mark.slow
def test_mutual_tls_and_access_control_by_certificate(
    certs: tuple[Path, Path], tmp_path: Path, processes: list[subprocess.Popen[str]]
) -> None:
    ours, other = certs
    endpoint, port = start_router(render("router-mtls-acl.json5", ours, tmp_path), processes)
    client = {role: render("client-mtls.json5", ours, tmp_path, role) for role in (*ROLES, "stranger")}

    # Refused at the door: plain TCP on the TLS port, TLS without a client certificate, another CA.
    assert refused([f"tcp/127.0.0.1:{port}"])
    assert refused([endpoint], render("client-tls.json5", ours, tmp_path))
    assert refused([endpoint], render("client-mtls.json5", other, tmp_path, "actor"))

    # An authorised actor's transitions reach an authorised replay (both the real commands).
    metrics, actor_metrics = free_port(), free_port()
    replay = command(
        "replay", "--connect", endpoint, "--bus-config", str(client["replay"]), "--run", RUN,
        "--dir", str(tmp_path / "replay"), "--metrics-port", str(metrics),
    )  # fmt: skip
    processes.append(replay)
    actor = command(
        "actor", "--connect", endpoint, "--bus-config", str(client["actor"]), "--run", RUN, "--envs", "1",
        "--batch-size", "4", "--alpha", "1", "--seed", "0", "--metrics-port", str(actor_metrics),
    )  # fmt: skip
    processes.append(actor)
    first_line(replay, re.escape("0 transitions restored"))
    observer, stranger = Inbox(), Inbox()
    evaluator = ZenohBus(connect=[endpoint], config_file=client["evaluator"])
    evaluator.subscribe(topics.transitions(RUN), observer)
    outsider = ZenohBus(connect=[endpoint], config_file=client["stranger"])  # our CA, a CN with no rights
    outsider.subscribe(topics.transitions(RUN), stranger)
    deadline = time.monotonic() + 120  # generous: a loaded 2-core box starts a process slowly
    # One batch of 4 stored, and its ack back at the actor (the replay may publish acks, the actor get them).
    while (
        counter(metrics, "inet_replay_inserts") < 4
        or counter(actor_metrics, "inet_actor_batches", result="acked") < 1
    ):
        assert actor.poll() is None and time.monotonic() < deadline, actor.communicate(timeout=10)[0]
        time.sleep(0.5)
    assert observer.payloads and not stranger.payloads

    # The learner's certificate gets samples from the replay; an unlisted CN's query reaches nobody.
    learner = ZenohBus(connect=[endpoint], config_file=client["learner"])
    (reply,) = learner.query(topics.sample(RUN), encode(SampleRequest("learner-test", 2)), timeout=10)
    assert len(decode(reply, SampleBatch).transitions) == 2
    assert outsider.query(topics.sample(RUN), encode(SampleRequest("stranger", 2)), timeout=2) == []

    # Only the learner's certificate publishes weights and answers for the latest ones.
    forger = ZenohBus(connect=[endpoint], config_file=client["actor"])
    weights = Inbox()
    evaluator.subscribe(topics.weights(RUN), weights)
    wait_matched(learner, topics.weights(RUN))
    forger.declare_queryable(topics.weights_latest(RUN), lambda payload: b"forged")
    forger.publish(topics.weights(RUN), b"forged")
    learner.publish(topics.weights(RUN), b"real")
    assert weights.wait_for(b"real")
    time.sleep(0.5)  # the forged put went first; give it time to arrive if the router let it through
    assert weights.payloads == [b"real"]
    assert evaluator.query(topics.weights_latest(RUN), timeout=2) == []
    learner.declare_queryable(topics.weights_latest(RUN), lambda payload: b"real")
    time.sleep(0.3)
    assert evaluator.query(topics.weights_latest(RUN), timeout=5) == [b"real"]
    for bus in (forger, learner, outsider, evaluator):
        bus.close()
    assert "stopped after" in stop(actor)
    assert "stopped with" in stop(replay)


@pytest.mark.slow
def test_a_rack_router_relays_to_the_core_and_checks_its_own_clients(
    certs: tuple[Path, Path], tmp_path: Path, processes: list[subprocess.Popen[str]]
) -> None:
    ours, _ = certs
    core, _ = start_router(render("router-mtls-acl.json5", ours, tmp_path), processes)
    rack_config = render(
        "router-mtls-acl.json5",
        ours,
        tmp_path,
        **{
            CORE_CONNECT: f'connect: {{ endpoints: ["{core}"] }},',
            f"{PLACEHOLDER}router.": f"{PLACEHOLDER}rack.",
        },
    )
    rack, _ = start_router(rack_config, processes)
    client = {role: render("client-mtls.json5", ours, tmp_path, role) for role in ROLES}
    at_core, at_rack = Inbox(), Inbox()
    replay = ZenohBus(connect=[core], config_file=client["replay"])
    replay.subscribe(topics.transitions(RUN), at_core)
    evaluator = ZenohBus(connect=[core], config_file=client["evaluator"])
    evaluator.subscribe(topics.weights(RUN), at_core)
    actor = ZenohBus(connect=[rack], config_file=client["actor"])
    learner = ZenohBus(connect=[rack], config_file=client["learner"])
    actor.subscribe(topics.acks(RUN, "a1"), at_rack)
    wait_matched(actor, topics.transitions(RUN))
    wait_matched(replay, topics.acks(RUN, "a1"))
    actor.publish(topics.transitions(RUN), b"transitions")
    actor.publish(topics.weights(RUN), b"forged")
    learner.publish(topics.weights(RUN), b"weights")
    replay.publish(topics.acks(RUN, "a1"), b"ack")
    assert at_core.wait_for(b"transitions") and at_core.wait_for(b"weights") and at_rack.wait_for(b"ack")
    time.sleep(0.5)
    assert b"forged" not in at_core.payloads
    # A sharded run's keys pass the same rules: shard 1's transitions and its sample queryable.
    shard = Inbox()
    replay.subscribe(topics.transitions(RUN, 1), shard)
    replay.declare_queryable(topics.sample(RUN, 1), lambda payload: b"from shard 1")
    wait_matched(actor, topics.transitions(RUN, 1))
    actor.publish(topics.transitions(RUN, 1), b"to shard 1")
    assert shard.wait_for(b"to shard 1")
    assert learner.query(topics.sample(RUN, 1), timeout=5) == [b"from shard 1"]
    for bus in (actor, learner, evaluator, replay):
        bus.close()
    for router in processes:
        stop(router)


@pytest.mark.slow
def test_a_plain_rack_router_relays_both_ways(tmp_path: Path, processes: list[subprocess.Popen[str]]) -> None:
    core, core_port = start_router(None, processes, "tcp")
    rack_config = render(
        "router-rack.json5", tmp_path, tmp_path, **{"CORE-ROUTER-HOST:7447": f"127.0.0.1:{core_port}"}
    )
    rack, _ = start_router(rack_config, processes, "tcp")
    at_core, at_rack = Inbox(), Inbox()
    with ZenohBus(connect=[core]) as central, ZenohBus(connect=[rack]) as actor:
        central.subscribe(topics.transitions(RUN), at_core)
        actor.subscribe(topics.weights(RUN), at_rack)
        wait_matched(actor, topics.transitions(RUN))
        wait_matched(central, topics.weights(RUN))
        actor.publish(topics.transitions(RUN), b"transitions")
        central.publish(topics.weights(RUN), b"weights")
        assert at_core.wait_for(b"transitions") and at_rack.wait_for(b"weights")
    for router in processes:
        stop(router)


@pytest.mark.slow
def test_tls_router_serves_tls_clients_only(
    certs: tuple[Path, Path], tmp_path: Path, processes: list[subprocess.Popen[str]]
) -> None:
    ours, other = certs
    endpoint, port = start_router(render("router-tls.json5", ours, tmp_path), processes)
    assert refused([f"tcp/127.0.0.1:{port}"])
    assert refused([endpoint], render("client-tls.json5", other, tmp_path))  # does not trust our router
    config = render("client-tls.json5", ours, tmp_path)
    inbox = Inbox()
    with (
        ZenohBus(connect=[endpoint], config_file=config) as sub,
        ZenohBus(connect=[endpoint], config_file=config) as pub,
    ):
        sub.subscribe(topics.transitions(RUN), inbox)
        wait_matched(pub, topics.transitions(RUN))
        pub.publish(topics.transitions(RUN), b"over tls")
        assert inbox.wait_for(b"over tls")
    stop(processes[0])


@pytest.mark.parametrize(
    "args",
    [
        ["replay", "--dir", "d"],
        ["actor"],
        ["learner", "--dir", "d"],
        ["evaluator", "--dir", "d"],
    ],
)
def test_a_broken_bus_config_is_a_clear_error(
    args: list[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    broken = tmp_path / "bus.json5"
    broken.write_text("{ mode: ", encoding="utf-8")
    connect = ["--connect", "tcp/127.0.0.1:1"]
    fails([*args, *connect, "--bus-config", str(broken)], capsys, "--bus-config", "not a usable zenoh config")
    monkeypatch.setenv("INET_BUS_CONFIG", str(broken))
    fails([*args, *connect], capsys, "not a usable zenoh config")
    monkeypatch.setenv("INET_BUS_CONFIG", str(tmp_path / "missing.json5"))
    fails([*args, *connect], capsys, "--bus-config: no such file")
