"""A remote actor box: the router and the replay in one network namespace, the actor in another.

The test makes two namespaces joined by a veth pair whose two ends hold the only addresses (a /30), and
removes them afterwards whatever happens. The actor's box has no loopback address at all, so nothing in
the actor can lean on 127.0.0.1: it reaches the router by the address given in INET_CONNECT, and the
replay box scrapes the actor's metrics across the link, as a central Prometheus would.
"""

from __future__ import annotations

import os
import re
import secrets
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from prometheus_client.parser import text_string_to_metric_families

from tests.helpers import command, first_line, stop

pytestmark = pytest.mark.slow
RUN = "remote"
PORT = 7447


@dataclass(frozen=True)
class Box:
    """One network namespace and its address on the link."""

    netns: str
    address: str

    @property
    def exec(self) -> list[str]:
        return ["ip", "netns", "exec", self.netns]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@pytest.fixture
def boxes() -> Iterator[tuple[Box, Box]]:
    """(central box, actor box): two namespaces, a veth pair between them, 10.213.7.1/30 and .2/30."""
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root")
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) to make network namespaces")
    tag = secrets.token_hex(3)
    central, actor = Box(f"inet-{tag}-central", "10.213.7.1"), Box(f"inet-{tag}-actor", "10.213.7.2")
    try:
        _ip("netns", "add", central.netns)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"`ip netns add` is not available here: {exc.stderr.strip()}")
    made = [central.netns]
    try:
        _ip("netns", "add", actor.netns)
        made.append(actor.netns)
        # Each end is created inside its namespace, so nothing is ever left in the host's.
        _ip(
            "-n", central.netns, "link", "add", "veth0", "type", "veth", "peer", "veth1", "netns", actor.netns
        )
        for box, link in ((central, "veth0"), (actor, "veth1")):
            _ip("-n", box.netns, "addr", "add", f"{box.address}/30", "dev", link)
            _ip("-n", box.netns, "link", "set", link, "up")
        # The central box's own services reach the router on its link address through its loopback
        # device (Linux routes local addresses there); the actor box keeps no loopback at all.
        _ip("-n", central.netns, "link", "set", "lo", "up")
        yield central, actor
    finally:
        for netns in made:  # deleting a namespace deletes its end of the pair, and so the pair
            subprocess.run(["ip", "netns", "del", netns], check=False, capture_output=True)


def _scrape(box: Box, address: str, port: int) -> dict[str, float]:
    """Every sample of the /metrics at address:port, fetched from inside `box`."""
    fetch = (
        "import sys, urllib.request; print(urllib.request.urlopen(sys.argv[1], timeout=5).read().decode())"
    )
    url = f"http://{address}:{port}/metrics"
    done = subprocess.run([*box.exec, sys.executable, "-c", fetch, url], capture_output=True, text=True)
    if done.returncode != 0:
        return {}
    return {
        sample.name: sample.value
        for family in text_string_to_metric_families(done.stdout)
        for sample in family.samples
        if not sample.labels
    }


def test_an_actor_in_another_namespace_feeds_the_replay(boxes: tuple[Box, Box], tmp_path: Path) -> None:
    central, actor_box = boxes
    addresses = subprocess.run(
        ["ip", "-n", actor_box.netns, "-o", "-4", "addr", "show"], check=True, capture_output=True, text=True
    ).stdout
    assert actor_box.address in addresses and "127.0.0.1" not in addresses, addresses
    endpoint = f"tcp/{central.address}:{PORT}"
    started = []
    try:
        router = command("router", "--listen", endpoint, prefix=central.exec)
        started.append(router)
        assert router.stdout is not None and "listening on " + endpoint in router.stdout.readline()
        replay = command(
            "replay", "--connect", endpoint, "--run", RUN, "--dir", str(tmp_path / "replay"),
            "--metrics-addr", central.address, "--metrics-port", "9102", prefix=central.exec,
        )  # fmt: skip
        started.append(replay)
        actor = command(
            "actor", "--run", RUN, "--envs", "1", "--batch-size", "4", "--alpha", "1", "--seed", "0",
            "--metrics-addr", actor_box.address, "--metrics-port", "9105",
            prefix=actor_box.exec, env={"INET_CONNECT": endpoint},
        )  # fmt: skip
        started.append(actor)
        first_line(replay, re.escape("0 transitions restored"))
        deadline = time.monotonic() + 120  # generous: a loaded 2-core box starts a process slowly
        while _scrape(actor_box, central.address, 9102).get("inet_replay_inserts_total", 0) < 4:
            assert actor.poll() is None and time.monotonic() < deadline, actor.communicate(timeout=10)[0]
            time.sleep(0.5)
        assert _scrape(central, actor_box.address, 9105).get("inet_actor_env_steps_total", 0) >= 4
        out = stop(actor)
        assert f"connected to {endpoint}" in out and "stopped after" in out, out
        assert "stopped with" in stop(replay)
        assert "router stopped" in stop(router)
    finally:
        for process in started:
            if process.poll() is None:
                process.kill()
                process.wait()
