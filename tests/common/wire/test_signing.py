"""Signatures: sealed messages open only for the trusted key of the right role, key files are checked."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest

from common.errors import WireError
from common.wire.codec import decode, encode
from common.wire.messages import Ack, Signed
from common.wire.signing import Credentials, KeyFileError, Keyring, Signer, make_keys, owns, role

ACK = Ack("actor0-1234abcd", 3, 16, False)


@pytest.fixture
def keys(tmp_path: Path) -> dict[str, Path]:
    return make_keys(tmp_path / "keys", ["replay", "learner", "actor0"])


def credentials(keys: dict[str, Path], name: str) -> Credentials:
    return Credentials(Signer.load(keys[name]), Keyring.load(keys[name].parent / "trusted.json"))


def test_a_sealed_message_opens_for_its_signers_role(keys: dict[str, Path]) -> None:
    sealed = credentials(keys, "replay").seal(ACK)
    ack, body, signer = credentials(keys, "actor0").open(sealed, Ack, "replay")
    assert (ack.actor_run_id, ack.seq, ack.accepted, signer) == (ACK.actor_run_id, 3, 16, "replay")
    assert body == encode(ACK)


def test_the_wrong_role_an_unsigned_message_and_a_forged_signature_are_refused(
    keys: dict[str, Path], tmp_path: Path
) -> None:
    actor = credentials(keys, "actor0")
    with pytest.raises(WireError) as caught:
        actor.open(credentials(keys, "learner").seal(ACK), Ack, "replay")
    assert caught.value.reason == "wrong_signer"
    with pytest.raises(WireError) as caught:
        actor.open(encode(ACK), Ack, "replay")
    assert caught.value.reason == "unsigned"
    # A key of the right name that is not the trusted one: the signature does not verify.
    impostor = Signer.generate("replay")
    with pytest.raises(WireError) as caught:
        actor.open(impostor.sign(encode(ACK)), Ack, "replay")
    assert caught.value.reason == "bad_signature"
    # The body changed after signing.
    envelope = decode(credentials(keys, "replay").seal(ACK), Signed)
    other = encode(Ack(ACK.actor_run_id, 4, 16, False))
    tampered = encode(Signed(envelope.signer, envelope.signature, other))
    with pytest.raises(WireError) as caught:
        actor.open(tampered, Ack, "replay")
    assert caught.value.reason == "bad_signature"
    # An untrusted name.
    with pytest.raises(WireError) as caught:
        actor.open(Signer.generate("replay9").sign(encode(ACK)), Ack, "replay")
    assert caught.value.reason == "bad_signature"


def test_the_unauthenticated_bus_takes_both_forms() -> None:
    plain = Credentials()
    assert not plain.authenticated
    assert plain.seal(ACK) == encode(ACK)
    assert plain.open(encode(ACK), Ack, "replay")[2] == ""
    assert plain.open(Signer.generate("replay").sign(encode(ACK)), Ack, "replay")[2] == "replay"


def test_roles_and_ownership() -> None:
    assert [role(n) for n in ("actor0", "actor-box2", "learner", "replay", "9x")] == [
        "actor",
        "actor",
        "learner",
        "replay",
        "",
    ]
    assert owns("actor0", "actor0-1234abcd")
    assert not owns("actor0", "actor01-1234abcd")
    assert not owns("actor1", "actor0-1234abcd")


def test_keys_are_private_and_kept_across_calls(keys: dict[str, Path]) -> None:
    for path in keys.values():
        assert stat.S_IMODE(path.stat().st_mode) == 0o600
        assert not Signer.exposed(path)
    before = keys["learner"].read_text()
    again = make_keys(keys["learner"].parent, ["learner", "actor1"])
    assert again["learner"].read_text() == before
    trusted = json.loads((keys["learner"].parent / "trusted.json").read_text())
    assert sorted(trusted) == ["actor0", "actor1", "learner", "replay"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("not json", "cannot read"),
        ("[]", "JSON object"),
        ('{"name": "learner"}', "ed25519_private"),
        ('{"name": "learner", "ed25519_private": "zz"}', "not an Ed25519 private key"),
        ('{"name": "Learner!", "ed25519_private": "00"}', "ed25519_private"),
    ],
)
def test_a_bad_signing_key_file_is_named(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.key"
    path.write_text(text)
    with pytest.raises(KeyFileError, match=message):
        Signer.load(path)


@pytest.mark.parametrize(
    ("text", "message"),
    [("{}", "no trusted keys"), ('{"learner": "00"}', "not an Ed25519 public key"), ('{"A": "00"}', "entry")],
)
def test_a_bad_trusted_keys_file_is_named(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "trusted.json"
    path.write_text(text)
    with pytest.raises(KeyFileError, match=message):
        Keyring.load(path)
    with pytest.raises(KeyFileError, match="cannot read"):
        Keyring.load(tmp_path / "missing.json")
