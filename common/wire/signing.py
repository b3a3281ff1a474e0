"""Ed25519 signatures on bus messages: who sent a message, checked before anything in it is trusted.

A signed message travels as a `Signed` envelope: the signer's key name, and its Ed25519 signature over
the blake2b-256 digest of the inner message's wire bytes (signing a 32-byte digest costs the same for
any payload; ed25519 over 5 MB of weights would hash them twice). A key's name says its role: the
lowercase letters it starts with ("learner", "replay", "actor" for "actor0" or "actor-box2"), and a
receiver names the role it takes each message from. An actor's key also owns its transitions: a
TransitionBatch is accepted only when its `actor_run_id` starts with the key's name and a dash, so one
actor's key cannot speak for another (docs/wire.md, deploy/README.md's threat model).

Key files (made by `instructionet up` or `instructionet keys`): a private key is a JSON file
`{"name": ..., "ed25519_private": hex}`, mode 0600; the trusted keys are one JSON file
`{name: ed25519 public key hex}`. With no trusted keys a receiver takes unsigned messages (and
unwraps signed ones unchecked): the bus is then unauthenticated, and every service says so at start.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from common.errors import InstructioNetError, WireError
from common.wire.codec import DEFAULT_MAX_BYTES, decode, encode, excerpt, message_type
from common.wire.messages import Signed

M = TypeVar("M")

CONTEXT = b"instructionet/signed/1\0"
"""Prefixed to the digest before signing, so a signature made for this bus means nothing elsewhere."""

TRUSTED_FILE = "trusted.json"
"""The trusted public keys' file name in a keys folder."""

ENVELOPE_BYTES = 256
"""What a Signed envelope adds to its body at most (the signer's name is at most 64 characters)."""

_NAME = re.compile(r"[a-z][a-z0-9_-]{0,63}")


class KeyFileError(InstructioNetError, ValueError):
    """A key file that is missing, unreadable or not what it claims."""


def role(name: str) -> str:
    """The role a key name speaks for: its leading lowercase letters ("actor0" -> "actor")."""
    found = re.match(r"[a-z]+", name)
    return found.group(0) if found else ""


def owns(signer: str, actor_run_id: str) -> bool:
    """Whether the key `signer` may send transitions numbered under `actor_run_id` (`signer-...`)."""
    return actor_run_id.startswith(f"{signer}-")


def _digest(body: bytes) -> bytes:
    return CONTEXT + hashlib.blake2b(body, digest_size=32).digest()


@dataclass(frozen=True)
class Signer:
    """A named private key that seals outgoing messages."""

    name: str
    key: Ed25519PrivateKey

    @classmethod
    def generate(cls, name: str) -> Signer:
        """A new key named `name` (a role's letters, then letters, digits, '-' or '_')."""
        if not _NAME.fullmatch(name):
            raise KeyFileError(f"key name {name!r} is not lowercase letters, digits, '-' and '_'")
        return cls(name, Ed25519PrivateKey.generate())

    @property
    def public_hex(self) -> str:
        """The public key, hex (what a trusted-keys file holds)."""
        return self.key.public_key().public_bytes_raw().hex()

    def sign(self, body: bytes) -> bytes:
        """The wire bytes of `body` (one encoded message) in a Signed envelope."""
        envelope = Signed(self.name, self.key.sign(_digest(body)), body)
        return encode(envelope, max_bytes=len(body) + ENVELOPE_BYTES)

    def save(self, path: Path) -> None:
        """Write the key to `path`, readable by its owner only (0600 from the start, never wider)."""
        text = json.dumps({"name": self.name, "ed25519_private": self.key.private_bytes_raw().hex()})
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(descriptor, "w", encoding="utf-8") as handle:
            handle.write(text + "\n")
        os.chmod(path, 0o600)  # O_CREAT's mode does not apply to a file that was there

    @classmethod
    def load(cls, path: Path) -> Signer:
        """The key in `path`; KeyFileError naming what is wrong."""
        fields = _read_json(path, "a signing key")
        name, private = fields.get("name"), fields.get("ed25519_private")
        if not isinstance(name, str) or not _NAME.fullmatch(name) or not isinstance(private, str):
            raise KeyFileError(f"{path}: a signing key is {{'name': ..., 'ed25519_private': hex}}")
        try:
            return cls(name, Ed25519PrivateKey.from_private_bytes(bytes.fromhex(private)))
        except ValueError as exc:
            raise KeyFileError(f"{path}: not an Ed25519 private key ({exc})") from None

    @staticmethod
    def exposed(path: Path) -> bool:
        """Whether others than the owner may read the key file (it should be 0600)."""
        return bool(path.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO))


@dataclass(frozen=True)
class Keyring:
    """The public keys a receiver trusts, by name."""

    keys: dict[str, Ed25519PublicKey]

    @classmethod
    def load(cls, path: Path) -> Keyring:
        """The trusted keys in `path` ({name: public key hex}); KeyFileError naming what is wrong."""
        fields = _read_json(path, "a trusted-keys file")
        keys: dict[str, Ed25519PublicKey] = {}
        for name, value in fields.items():
            if not _NAME.fullmatch(name) or not isinstance(value, str):
                raise KeyFileError(f"{path}: entry {excerpt(name)} is not name: public key hex")
            try:
                keys[name] = Ed25519PublicKey.from_public_bytes(bytes.fromhex(value))
            except ValueError as exc:
                raise KeyFileError(f"{path}: {name}: not an Ed25519 public key ({exc})") from None
        if not keys:
            raise KeyFileError(f"{path}: no trusted keys in it")
        return cls(keys)

    def verify(self, envelope: Signed) -> None:
        """Raise WireError unless `envelope`'s signature is its named signer's."""
        key = self.keys.get(envelope.signer)
        if key is None:
            raise WireError("bad_signature", f"signer {excerpt(envelope.signer)} is not a trusted key")
        try:
            key.verify(envelope.signature, _digest(envelope.body))
        except InvalidSignature:
            raise WireError("bad_signature", f"the signature is not {envelope.signer}'s") from None


def _read_json(path: Path, what: str) -> dict[str, object]:
    try:
        fields = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise KeyFileError(f"{path}: cannot read {what}: {exc}") from None
    if not isinstance(fields, dict):
        raise KeyFileError(f"{path}: {what} is a JSON object")
    return fields


@dataclass(frozen=True)
class Credentials:
    """What a service signs with and whom it trusts (both None: the unauthenticated bus).

    Attributes:
        signer: seals every message the service publishes (None: they go unsigned).
        trusted: the keys whose messages it accepts (None: it accepts any message, signed or not).
    """

    signer: Signer | None = None
    trusted: Keyring | None = None

    @property
    def authenticated(self) -> bool:
        """Whether incoming messages must carry a trusted signature."""
        return self.trusted is not None

    def seal(self, message: object, max_bytes: int = DEFAULT_MAX_BYTES) -> bytes:
        """`message`'s wire bytes, signed when there is a signer."""
        body = encode(message, max_bytes=max_bytes)
        return body if self.signer is None else self.signer.sign(body)

    def open(
        self, payload: bytes, expected_type: type[M], sender: str, max_bytes: int = DEFAULT_MAX_BYTES
    ) -> tuple[M, bytes, str]:
        """The message in `payload`, its inner wire bytes, and its signer ("" when unsigned).

        Args:
            sender: the role the message must come from ("learner", "replay", "actor").

        Raises:
            WireError: the codec's reasons, or "unsigned" / "bad_signature" / "wrong_signer" when
                trusted keys are set and the message is not signed by a trusted key of `sender`'s role.
        """
        if message_type(payload) != Signed.__name__:
            if self.trusted is not None:
                raise WireError("unsigned", f"a {expected_type.__name__} must be signed")
            return decode(payload, expected_type, max_bytes=max_bytes), payload, ""
        envelope = decode(payload, Signed, max_bytes=max_bytes + ENVELOPE_BYTES)
        if self.trusted is not None:
            if role(envelope.signer) != sender:
                raise WireError(
                    "wrong_signer",
                    f"a {expected_type.__name__} comes from a {sender} key, not {excerpt(envelope.signer)}",
                )
            self.trusted.verify(envelope)
        return decode(envelope.body, expected_type, max_bytes=max_bytes), envelope.body, envelope.signer


UNAUTHENTICATED = Credentials()
"""No key and no trusted keys: the default of every service (and what tests and benchmarks use)."""


def make_keys(folder: Path, names: list[str]) -> dict[str, Path]:
    """A new key per name in `folder` (NAME.key, 0600) and `trusted.json` with all of them; the key paths.

    Keys already in `folder` are kept (a restarted run keeps its identities); `trusted.json` is
    rewritten with every key there.
    """
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    paths = {}
    for name in names:
        path = folder / f"{name}.key"
        if not path.exists():
            Signer.generate(name).save(path)
        paths[name] = path
    trusted = {}
    for path in sorted(folder.glob("*.key")):
        signer = Signer.load(path)
        trusted[signer.name] = signer.public_hex
    (folder / TRUSTED_FILE).write_text(json.dumps(trusted, indent=1) + "\n", encoding="utf-8")
    return paths
