"""Shared test helpers: the command's error contract, free loopback ports, the command as a process."""

from __future__ import annotations

import collections
import os
import re
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Mapping, Sequence

import pytest

from cli import main


def fails(argv: list[str], capsys: pytest.CaptureFixture[str], *expected: str) -> str:
    """Run the command in process: status 2, an `error: ...` naming each of `expected`, no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and "error: " in err, err
    for text in expected:
        assert text in err, err
    return err


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def command(
    *args: str, prefix: Sequence[str] = (), env: Mapping[str, str] | None = None
) -> subprocess.Popen[str]:
    """`instructionet ARGS` as a separate process, stdout and stderr together, unbuffered.

    `prefix` runs it through another command (e.g. `ip netns exec NS`); `env` adds variables.
    """
    return subprocess.Popen(
        [*prefix, sys.executable, "-m", "cli", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
    )


def stop(process: subprocess.Popen[str]) -> str:
    """SIGTERM a command process, wait for it, check it exited 0, and return what it printed."""
    process.send_signal(signal.SIGTERM)
    out, _ = process.communicate(timeout=30)
    assert process.returncode == 0, out
    return out


def bad_payloads(valid: bytes, max_bytes: int) -> dict[str, bytes]:
    """What a service must refuse on a key where `valid` is a good message: name -> payload.

    Random bytes, the message truncated, its envelope with the next schema version, a message of
    another type (an Ack, or a SampleRequest where `valid` is an Ack), and one byte over `max_bytes`
    (the service's decode limit for that key).
    """
    import msgpack

    from common.wire.codec import decode, encode
    from common.wire.messages import SCHEMA_VERSION, Ack, SampleRequest

    envelope = msgpack.unpackb(valid, raw=False, strict_map_key=False)
    other = SampleRequest("someone", 1) if isinstance(decode(valid), Ack) else Ack("someone", 0, 1, False)
    return {
        "random": bytes(range(251, 256)) + os.urandom(64),
        "truncated": valid[: len(valid) // 2],
        "schema_version": msgpack.packb({**envelope, "version": SCHEMA_VERSION + 1}),
        "wrong_type": encode(other),
        "oversized": b"\x00" * (max_bytes + 1),
    }


def first_line(process: subprocess.Popen[str], pattern: str) -> re.Match[str]:
    """The match of the first line the process prints that `pattern` (a regex) matches.

    Log lines may come first. AssertionError with everything it read when the process ends without one.
    """
    assert process.stdout is not None
    read = []
    for line in process.stdout:
        found = re.search(pattern, line)
        if found:
            return found
        read.append(line)
    raise AssertionError(f"the process ended without printing {pattern!r}:\n{''.join(read)}")


class Followed:
    """The last lines a process printed, read by a daemon thread until the pipe closes."""

    def __init__(self, process: subprocess.Popen[str], keep: int) -> None:
        assert process.stdout is not None
        stream = process.stdout
        self.lines: collections.deque[str] = collections.deque(maxlen=keep)
        self._thread = threading.Thread(target=lambda: self.lines.extend(stream), daemon=True)
        self._thread.start()

    def text(self, wait: float = 0.0) -> str:
        """What was kept; with `wait`, first up to that many seconds for the pipe to close."""
        self._thread.join(wait)
        return "".join(self.lines)


def follow(process: subprocess.Popen[str], keep: int = 200) -> Followed:
    """Read the rest of what the process prints in a daemon thread, keeping its last `keep` lines.

    A service that prints status lines into a pipe nobody reads blocks once the pipe is full; tests
    that run services for minutes follow them (and show the kept lines when something fails).
    """
    return Followed(process, keep)
