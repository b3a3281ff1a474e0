"""An outside client that attacks a run over Zenoh, written from docs/wire.md alone.

It imports nothing of the project (`test_outsider.py` checks that by AST): only zenoh, msgpack,
zstandard, numpy, cryptography and the standard library, as a stranger on the bus would. Everything it
knows of the wire is restated here from the documentation: the message layout (a msgpack map
{"type", "version", "body"}, numpy arrays as ext type 1 = [dtype str, shape, raw bytes]), the key
expressions and the Signed envelope.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import zenoh
import zstandard
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey

# ---------------------------------------------------------------- key expressions
# Restated from common/wire/topics.py (docs/wire.md, "Keys and QoS"); deliberately not imported.


def transitions_key(run: str) -> str:
    return f"inet/{run}/transitions"


def acks_key(run: str, actor_run_id: str) -> str:
    return f"inet/{run}/acks/{actor_run_id}"


def all_acks_key(run: str) -> str:
    return f"inet/{run}/acks/*"


def weights_key(run: str) -> str:
    return f"inet/{run}/weights/data"


def weights_latest_key(run: str) -> str:
    return f"inet/{run}/weights/latest"


def sample_key(run: str) -> str:
    return f"inet/{run}/replay/sample"


def liveliness_key(run: str, role: str, instance: str) -> str:
    return f"inet/{run}/alive/{role}/{instance}"


def all_liveliness_key(run: str, role: str) -> str:
    return f"inet/{run}/alive/{role}/*"


# ---------------------------------------------------------------- the wire

SCHEMA_VERSION = 1
ARRAY_EXT = 1
SIGNING_CONTEXT = b"instructionet/signed/1\0"


def _default(value: object) -> object:
    if isinstance(value, np.ndarray):
        array = np.ascontiguousarray(value)
        return msgpack.ExtType(
            ARRAY_EXT, msgpack.packb([array.dtype.str, list(array.shape), array.tobytes()])
        )
    raise TypeError(f"cannot put {type(value).__name__} on the wire")


def _ext_hook(code: int, blob: bytes) -> object:
    if code != ARRAY_EXT:
        return msgpack.ExtType(code, blob)
    dtype, shape, raw = msgpack.unpackb(blob)
    return np.frombuffer(raw, dtype=dtype).reshape(shape)


def encode(kind: str, body: dict[str, Any], version: object = SCHEMA_VERSION) -> bytes:
    """A message as the services' codec lays it out: "type" first, then "version", then "body"."""
    return msgpack.packb(
        {"type": kind, "version": version, "body": body}, default=_default, use_bin_type=True
    )


def decode(payload: bytes) -> dict[str, Any]:
    """The envelope {"type", "version", "body"} of one payload (arrays as read-only numpy views)."""
    return msgpack.unpackb(payload, raw=False, ext_hook=_ext_hook, strict_map_key=False)


def unwrap(payload: bytes) -> dict[str, Any]:
    """The envelope of a payload, opened without checking its signature if it is a Signed one."""
    message = decode(payload)
    while isinstance(message, dict) and message.get("type") == "Signed":
        message = decode(message["body"]["body"])
    return message


def acks_heard(items: list[tuple[str, bytes]]) -> list[dict[str, Any]]:
    """The Ack bodies among what was heard on ack keys (garbage others sent there left out)."""
    found = []
    for _, payload in items:
        try:
            message = unwrap(payload)
        except Exception:  # whatever does not parse is not an ack
            continue
        if not isinstance(message, dict) or message.get("type") != "Ack":
            continue
        body = message.get("body")
        if isinstance(body, dict) and {"seq", "accepted", "duplicate"} <= set(body):
            found.append(body)
    return found


class Key:
    """An Ed25519 key under a name: one we made up, or one stolen from a key file."""

    def __init__(self, name: str, private: Ed25519PrivateKey) -> None:
        self.name = name
        self.private = private

    @classmethod
    def generate(cls, name: str) -> Key:
        return cls(name, Ed25519PrivateKey.generate())

    @classmethod
    def load(cls, path: Path) -> Key:
        """A key file as docs/wire.md describes it: {"name": ..., "ed25519_private": hex}."""
        fields = json.loads(Path(path).read_text(encoding="utf-8"))
        return cls(
            fields["name"], Ed25519PrivateKey.from_private_bytes(bytes.fromhex(fields["ed25519_private"]))
        )

    def sign(self, body: bytes, version: object = SCHEMA_VERSION) -> bytes:
        """`body` (one encoded message) in a Signed envelope, signed by this key."""
        digest = hashlib.blake2b(body, digest_size=32).digest()
        signature = self.private.sign(SIGNING_CONTEXT + digest)
        return encode("Signed", {"signer": self.name, "signature": signature, "body": body}, version)


# ---------------------------------------------------------------- poisoned payloads

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def zstd_claiming(claimed: int, block: bytes = b"\x00", kind: int = 1) -> bytes:
    """A tiny zstd frame whose header says it holds `claimed` bytes.

    One block follows: an RLE block (kind 1) of one byte by default, or a "compressed" block (kind 2)
    of `block`'s junk bytes. A decoder that trusts the header allocates `claimed` bytes.
    """
    descriptor = 0b1110_0000  # an 8-byte content size, single segment (no window descriptor), no checksum
    size = len(block) if kind == 2 else 1
    header = 1 | (kind << 1) | (size << 3)  # last block
    return (
        ZSTD_MAGIC + bytes([descriptor]) + struct.pack("<Q", claimed) + header.to_bytes(3, "little") + block
    )


PUSH = 5
"""The mode that reads no other label and no cursor (docs/env.md): the simplest row that can be trained on."""


def scratch_batch(
    actor_run_id: str, seq: int, rows: int = 4, height: int = 128, width: int = 128
) -> dict[str, Any]:
    """A TransitionBatch body made from nothing: `rows` PUSH steps of one episode on a black image."""
    image = zstandard.ZstdCompressor(level=1).compress(bytes(height * width * 3))  # states its size
    mask = bytes((height * width + 7) // 8)
    row = {
        "episode_id": 0,
        "index": 0,
        "image_shape": [height, width, 3],
        "image": image,
        "instruction": b"",  # the empty instruction stack
        "phase": 0,
        "recolor": None,
        "mode": PUSH,
        "rotation": 0,
        "translation": 0,
        "shape": 0,
        "color": 0,
        "button": 0,
        "click": [0, 0],
        "release": [0, 0],
        "click_mask": mask,
        "release_mask": mask,
        "policy_version": 0,
        "reward": 0.0,
        "terminated": False,
        "truncated": False,
        "gave_up": False,
    }
    return {
        "actor_run_id": actor_run_id,
        "seq": seq,
        "transitions": [{**row, "index": i} for i in range(rows)],
        "instructions": [],
    }


def batch_body(template: dict[str, Any], actor_run_id: str, seq: int) -> dict[str, Any]:
    """A copy of a TransitionBatch body (as `decode` gave it) under another run id and seq."""
    return {
        "actor_run_id": actor_run_id,
        "seq": seq,
        "transitions": [dict(t) for t in template["transitions"]],
        "instructions": [dict(i) for i in template["instructions"]],
    }


def zeroed(weights: dict[str, Any], version: int, learner_run_id: str) -> dict[str, Any]:
    """A Weights body of the same config with every tensor zeroed, published as `version`."""
    return {
        "learner_run_id": learner_run_id,
        "policy_version": version,
        "config": weights["config"],
        "tensors": {name: np.zeros_like(t) for name, t in weights["tensors"].items()},
    }


def fake_run_id(name: str = "mallory") -> str:
    return f"{name}-{os.urandom(4).hex()}"


# ---------------------------------------------------------------- the session


def open_session(endpoint: str) -> zenoh.Session:
    """A client session to exactly `endpoint`: no listening, no multicast scouting, no gossip."""
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    config.insert_json5("listen/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(config)


class Inbox:
    """What a subscription heard: (key, payload) in arrival order, with waits."""

    def __init__(self, keep: int = 10_000) -> None:
        self.items: list[tuple[str, bytes]] = []
        self._keep = keep
        self._changed = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._changed:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))
            del self.items[: -self._keep]
            self._changed.notify_all()

    def snapshot(self) -> list[tuple[str, bytes]]:
        with self._changed:
            return list(self.items)

    def wait(self, condition: Callable[[list[tuple[str, bytes]]], bool], timeout: float) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: condition(self.items), timeout)


class Attacker:
    """One client session on a run, with what it needs to listen, forge and flood."""

    def __init__(self, endpoint: str, run: str) -> None:
        self.run = run
        self.session = open_session(endpoint)
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._declared: list[Any] = []

    def _publisher(self, key: str) -> zenoh.Publisher:
        if key not in self._publishers:  # reliable and blocking, as the services publish their data
            self._publishers[key] = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
        return self._publishers[key]

    def publish(self, key: str, payload: bytes) -> None:
        self._publisher(key).put(payload)

    def matched(self, key: str) -> bool:
        return bool(self._publisher(key).matching_status.matching)

    def wait_matched(self, key: str, timeout: float = 30.0) -> None:
        deadline = time.monotonic() + timeout
        while not self.matched(key):
            if time.monotonic() > deadline:
                raise TimeoutError(f"nobody subscribes to {key}")
            time.sleep(0.05)

    def listen(self, key_expr: str, keep: int = 10_000) -> Inbox:
        inbox = Inbox(keep)
        self._declared.append(self.session.declare_subscriber(key_expr, inbox))
        return inbox

    def query(self, key: str, payload: bytes = b"", timeout: float = 5.0) -> tuple[list[bytes], list[str]]:
        """(ok replies, error replies) of one query."""
        ok, errors = [], []
        for reply in self.session.get(key, payload=payload, timeout=timeout):
            if reply.ok is not None:
                ok.append(reply.ok.payload.to_bytes())
            elif reply.err is not None:
                errors.append(reply.err.payload.to_string())
        return ok, errors

    def token(self, key: str) -> Any:
        found = self.session.liveliness().declare_token(key)
        self._declared.append(found)
        return found

    def alive(self, key_expr: str, timeout: float = 5.0) -> list[str]:
        """The liveliness tokens present on `key_expr`."""
        return [str(r.ok.key_expr) for r in self.session.liveliness().get(key_expr, timeout=timeout) if r.ok]

    def close(self) -> None:
        for declared in reversed(self._declared):
            try:
                declared.undeclare()
            except Exception:  # already gone with the session
                pass
        self._declared = []
        for publisher in self._publishers.values():
            try:
                publisher.undeclare()
            except Exception:
                pass
        self._publishers = {}
        self.session.close()


# ---------------------------------------------------------------- MCAP files

MCAP_MAGIC = b"\x89MCAP0\r\n"
FOOTER_BYTES = 1 + 8 + 8 + 8 + 4  # opcode, record length, summary start, summary offset start, summary CRC


def mcap_places(data: bytes) -> dict[str, int]:
    """A byte offset inside each part of an MCAP file: its header record, its data, its summary.

    "header": a byte of the Header record's library string; "data": the middle of the data section
    (inside a chunk); "summary": the middle of the summary section (from the Footer's summary start).
    """
    if not (data.startswith(MCAP_MAGIC) and data.endswith(MCAP_MAGIC)):
        raise ValueError("not an MCAP file")
    at = len(MCAP_MAGIC)
    opcode, length = data[at], struct.unpack_from("<Q", data, at + 1)[0]
    if opcode != 0x01:
        raise ValueError(f"the first record is opcode {opcode:#x}, not a Header")
    header_end = at + 9 + length
    profile = struct.unpack_from("<I", data, at + 9)[0]
    library_at = at + 9 + 4 + profile + 4
    footer = len(data) - len(MCAP_MAGIC) - FOOTER_BYTES
    if data[footer] != 0x02:
        raise ValueError("no Footer record before the closing magic")
    summary_start = struct.unpack_from("<Q", data, footer + 9)[0]
    if not header_end < summary_start < footer:
        raise ValueError("no summary section")
    return {
        "header": library_at + 1,
        "data": (header_end + summary_start) // 2,
        "summary": (summary_start + footer) // 2,
    }


def flipped(data: bytes, offset: int) -> bytes:
    """`data` with every bit of the byte at `offset` inverted."""
    return data[:offset] + bytes([data[offset] ^ 0xFF]) + data[offset + 1 :]
