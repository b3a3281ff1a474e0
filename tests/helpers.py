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
from typing import Any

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


SPOILS = {
    "label": "color",
    "empty_mask": "click_mask",
    "image_frame": "image",
    "instruction_image": "instruction",
    "mask_size": "click_mask",
}
"""The kinds of row that cannot be trained on (`spoiled`) -> the field each one is refused by."""


def spoiled(batch: Any, kind: str) -> tuple[Any, int]:
    """`batch` (a TransitionBatch) with one row that cannot be trained on, and that row's index.

    Kinds (SPOILS): a colour outside every palette, an empty click mask where the mode reads a click,
    an image frame of another size, the row's instruction image of another size, and a click mask
    one byte short: the Transition constructor refuses that one, so it is built around it (the codec
    refuses it on the wire).
    """
    from dataclasses import replace

    import numpy as np

    from common.wire.images import compress_image
    from common.wire.labels import MAX_PALETTE
    from common.wire.messages import TransitionBatch
    from common.wire.validate import NEEDS

    rows, images = list(batch.transitions), list(batch.instructions)
    small = compress_image(np.zeros((16, 16, 3), np.uint8))
    if kind == "instruction_image":
        row = next(i for i, t in enumerate(rows) if t.instruction)
        at = next(
            i
            for i, m in enumerate(images)
            if (m.episode_id, m.digest) == (rows[row].episode_id, rows[row].instruction)
        )
        images[at] = replace(images[at], image=small)
    else:
        row = (
            next(i for i, t in enumerate(rows) if t.mode in NEEDS["click"])
            if "mask" in kind
            else len(rows) // 2
        )
        t = rows[row]
        if kind == "label":
            rows[row] = replace(t, color=MAX_PALETTE)
        elif kind == "empty_mask":
            rows[row] = replace(t, click_mask=bytes(len(t.click_mask)))
        elif kind == "image_frame":
            rows[row] = replace(t, image=small)
        elif kind == "mask_size":
            rows[row] = replace(t)
            object.__setattr__(rows[row], "click_mask", t.click_mask[:-1])
        else:
            raise ValueError(f"no such spoil {kind!r}")
    return TransitionBatch(batch.actor_run_id, batch.seq, tuple(rows), tuple(images)), row
