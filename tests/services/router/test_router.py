"""`instructionet router`: clients reach each other through it on loopback; it stops cleanly; bad input."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cli import main
from common.wire.zenoh_bus import ZenohBus
from tests.helpers import command, fails, free_port, stop


def test_clients_talk_through_the_router_which_stops_on_sigterm() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = command("router", "--listen", endpoint)
    try:
        assert router.stdout is not None
        first = router.stdout.readline()
        assert "listening on " + endpoint in first, first
        received: list[bytes] = []
        got = threading.Event()
        sub_bus = ZenohBus(connect=[endpoint])
        pub_bus = ZenohBus(connect=[endpoint])

        def on_message(key: str, payload: bytes) -> None:
            received.append(payload)
            got.set()

        sub_bus.subscribe("inet/test/**", on_message)
        deadline = time.monotonic() + 10
        while not pub_bus.matched("inet/test/x") and time.monotonic() < deadline:
            time.sleep(0.05)
        pub_bus.publish("inet/test/x", b"hello", reliable=True)
        assert got.wait(10) and received == [b"hello"]
        pub_bus.close()
        sub_bus.close()
        assert "router stopped" in stop(router)
    finally:
        if router.poll() is None:
            router.kill()


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--config", "missing.json5"], "--config missing.json5: no such file"),
        (["--listen", "tcp/127.0.0.1:notaport"], "cannot start the router"),
    ],
)
def test_bad_input_is_a_clear_error(
    args: list[str],
    expected: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    fails(["router", *args], capsys, expected)


def test_a_broken_config_file_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = tmp_path / "router.json5"
    config.write_text("{ mode: ", encoding="utf-8")
    assert main(["router", "--config", str(config)]) == 2
    assert "not a usable zenoh config" in capsys.readouterr().err


def test_the_router_listens_on_loopback_unless_told_otherwise() -> None:
    from services.router.config import RouterConfig

    assert RouterConfig().endpoints == ("tcp/127.0.0.1:7447",)
    assert RouterConfig(listen=("tcp/0.0.0.0:7447",)).endpoints == ("tcp/0.0.0.0:7447",)


def test_a_session_that_does_not_close_does_not_hold_the_process_at_exit() -> None:
    # `instructionet router` (the script's `cli.run`) with a close that hangs past its time; zenoh's
    # exit hook would then wait for the session, so the process must leave without running exit hooks
    # at all (the one registered here stands in for zenoh's), with the command's own status.
    script = (
        "import atexit, sys, threading\n"
        "import services.router.main as router\n"
        "from services import signals\n"
        "router.close_within = lambda close, what: signals.close_within(\n"
        "    threading.Event().wait, what, seconds=0.1)\n"
        "atexit.register(print, 'an exit hook ran', flush=True)\n"
        f"sys.argv = ['instructionet', 'router', '--listen', 'tcp/127.0.0.1:{free_port()}']\n"
        "from cli import run\n"
        "run()\n"
    )
    process = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    try:
        assert process.stdout is not None
        first = process.stdout.readline()
        assert "listening on " in first, first
        output = stop(process)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, output
    assert "the router's session did not close within 0.1 s" in output
    assert "router stopped" in output and "an exit hook ran" not in output
