"""The wire codec: exact round trips of every message, and each kind of bad input rejected by reason."""

from __future__ import annotations

import dataclasses
from typing import Any

import msgpack
import numpy as np
import pytest

from common.errors import InstructioNetError, WireError
from common.wire import codec
from common.wire.messages import (
    MESSAGES,
    SCHEMA_VERSION,
    Ack,
    EvalReport,
    Heartbeat,
    InstructionImage,
    SampleBatch,
    SampleRequest,
    Signed,
    Transition,
    TransitionBatch,
    Weights,
    WeightsAnnouncement,
)

SHAPE = (8, 8, 3)


def transition(episode: int = 3, index: int = 0, instruction: bytes = b"\x01" * 16) -> Transition:
    return Transition(
        episode_id=episode,
        index=index,
        image_shape=SHAPE,
        image=bytes(np.random.default_rng(40).integers(0, 256, 40, dtype=np.uint8)),
        instruction=instruction,
        phase=1,
        recolor=(2, 5),
        mode=3,
        rotation=0,
        translation=7,
        shape=12,
        color=4,
        button=1,
        click=(1, 2),
        release=(7, 7),
        click_mask=bytes([0b10000000] + [0] * 7),
        release_mask=bytes(8),
        policy_version=41,
        reward=-0.5,
        terminated=False,
        truncated=False,
        gave_up=True,
    )


def instruction(episode: int = 3) -> InstructionImage:
    return InstructionImage(episode, b"\x01" * 16, b"zstd frame")


def examples() -> list[object]:
    batch = TransitionBatch(
        "actor-7f3a",
        12,
        (transition(index=0), transition(index=1, instruction=b""), transition(index=2)),
        (instruction(),),
    )
    return [
        instruction(),
        transition(),
        dataclasses.replace(transition(), recolor=None),
        batch,
        TransitionBatch("actor-empty", 0, ()),
        Ack("actor-7f3a", 12, 3, False),
        WeightsAnnouncement("learner-1", 100, 123_456),
        Weights(
            "learner-1",
            100,
            "tiny",
            {name: (np.arange(24) % 7).astype(name).reshape(2, 3, 4) for name in codec.ARRAY_DTYPES},
        ),
        SampleRequest("learner-1", 64),
        SampleBatch(batch.transitions, batch.instructions, 1000, 5000),
        EvalReport("learner-1", 100, "rc-4/test", 50, 0.9, 0.8, 0.5, 1.25),
        Heartbeat("actor", "0", "actor-7f3a", 1.7e9, 41, {"transitions_total": 12.0}),
        Signed("replay", bytes(range(64)), b"\x83\xa4type"),
    ]


def same(a: Any, b: Any) -> bool:
    """Deep equality: fields of messages, arrays by dtype, shape and values."""
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(
            same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return isinstance(b, tuple) and len(a) == len(b) and all(map(same, a, b))
    return type(a) is type(b) and a == b


@pytest.mark.parametrize("message", examples(), ids=lambda m: type(m).__name__)
def test_every_message_round_trips_exactly(message: object) -> None:
    data = codec.encode(message)
    assert same(codec.decode(data), message)
    assert same(codec.decode(data, type(message)), message)


def test_every_message_type_has_an_example() -> None:
    assert {type(m) for m in examples()} == set(MESSAGES)


def test_the_envelope_is_plain_msgpack_with_tag_and_version() -> None:
    raw = msgpack.unpackb(codec.encode(Ack("a", 1, 2, True)))
    assert raw == {
        "type": "Ack",
        "version": SCHEMA_VERSION,
        "body": {"actor_run_id": "a", "seq": 1, "accepted": 2, "duplicate": True},
    }


def test_arrays_travel_little_endian_and_contiguous() -> None:
    big_endian = np.arange(6, dtype=">i4").reshape(2, 3)
    strided = np.arange(20, dtype=np.float32).reshape(4, 5)[:, ::2]
    weights = Weights("l", 0, "tiny", {"big": big_endian, "strided": strided, "scalar": np.array(2.5)})
    out = codec.decode(codec.encode(weights), Weights).tensors
    assert out["big"].dtype.str == "<i4" and np.array_equal(out["big"], big_endian)
    assert np.array_equal(out["strided"], strided)
    assert out["scalar"].shape == () and out["scalar"] == 2.5
    ext = msgpack.unpackb(codec.encode(weights), ext_hook=lambda code, data: (code, data))
    code, data = ext["body"]["tensors"]["strided"]
    assert code == codec.ARRAY_EXT
    assert msgpack.unpackb(data) == ["<f4", [4, 3], strided.tobytes()]


@pytest.mark.parametrize("array", [np.array([object()]), np.array([1 + 2j]), np.array(["text"])])
def test_non_numeric_arrays_cannot_be_encoded(array: np.ndarray) -> None:
    with pytest.raises(WireError) as error:
        codec.encode(Weights("l", 0, "tiny", {"x": array}))
    assert error.value.reason == "bad_array"


def test_values_of_unknown_types_cannot_be_encoded() -> None:
    with pytest.raises(WireError) as error:
        codec.encode(Heartbeat("actor", "0", "r", 0.0, 0, {"x": {1, 2}}))  # type: ignore[dict-item]
    assert error.value.reason == "bad_field"
    with pytest.raises(WireError) as error:
        codec.encode({"type": "Ack"})
    assert error.value.reason == "unknown_type"


def test_a_big_weights_message_needs_a_raised_limit() -> None:
    tensors = {f"block{i}": np.full((1024, 1024, 5), i, np.float32) for i in range(4)}  # 80 MiB
    weights = Weights("l", 9, "paper", tensors)
    with pytest.raises(WireError) as error:
        codec.encode(weights)
    assert error.value.reason == "too_large"
    limit = 128 * 1024 * 1024
    data = codec.encode(weights, max_bytes=limit)
    with pytest.raises(WireError) as error:
        codec.decode(data)
    assert error.value.reason == "too_large"
    out = codec.decode(data, Weights, max_bytes=limit)
    assert out.nbytes == weights.nbytes and np.array_equal(out.tensors["block3"], tensors["block3"])


def envelope(body: Any, type_: Any = "Ack", version: Any = SCHEMA_VERSION) -> bytes:
    return msgpack.packb({"type": type_, "version": version, "body": body})


def ext(header: list[Any]) -> msgpack.ExtType:
    return msgpack.ExtType(codec.ARRAY_EXT, msgpack.packb(header))


ACK = {"actor_run_id": "a", "seq": 1, "accepted": 2, "duplicate": False}
GOOD = codec.encode(examples()[3])


@pytest.mark.parametrize(
    ("data", "reason"),
    [
        (b"\xc1" + bytes(range(64)), "not_msgpack"),  # fixed bytes: xdist workers collect the same ids
        (GOOD[: len(GOOD) // 2], "not_msgpack"),
        (GOOD + b"\x00", "not_msgpack"),
        (b"", "not_msgpack"),
        (msgpack.packb([1, 2, 3]), "bad_envelope"),
        (msgpack.packb({"type": "Ack", "body": ACK}), "bad_envelope"),
        (envelope(ACK, version=SCHEMA_VERSION + 1), "bad_version"),
        (envelope(ACK, version="1"), "bad_version"),
        (envelope(ACK, version=True), "bad_version"),  # equal to 1 in Python, but not the version
        (envelope(ACK, version=float(SCHEMA_VERSION)), "bad_version"),
        (envelope(ACK, type_="Pickle"), "unknown_type"),
        (envelope(ACK, type_=7), "unknown_type"),
        (envelope({**ACK, "seq": "1"}), "bad_field"),
        (envelope({**ACK, "seq": True}), "bad_field"),
        (envelope({**ACK, "duplicate": 0}), "bad_field"),
        (envelope({**ACK, "extra": 1}), "bad_field"),
        (envelope({k: v for k, v in ACK.items() if k != "seq"}), "bad_field"),
        (envelope([1, 2]), "bad_field"),
        (envelope({"learner_run_id": "l", "count": 0}, "SampleRequest"), "bad_field"),
        (envelope({**ACK, "actor_run_id": msgpack.ExtType(9, b"")}), "bad_array"),
        (envelope({**ACK, "actor_run_id": msgpack.ExtType(1, b"\xc1")}), "bad_array"),
        (
            envelope({**ACK, "actor_run_id": msgpack.ExtType(1, msgpack.packb(["|O", [1], b"x"]))}),
            "bad_array",
        ),
        (
            envelope({**ACK, "actor_run_id": msgpack.ExtType(1, msgpack.packb(["<f4", [2], b"x"]))}),
            "bad_array",
        ),
        (
            envelope({**ACK, "actor_run_id": msgpack.ExtType(1, msgpack.packb(["<f4", [-1], b""]))}),
            "bad_array",
        ),
    ],
)
def test_bad_bytes_are_rejected_by_reason(data: bytes, reason: str) -> None:
    with pytest.raises(WireError) as error:
        codec.decode(data)
    assert error.value.reason == reason
    assert isinstance(error.value, InstructioNetError) and isinstance(error.value, ValueError)
    assert str(error.value).startswith(reason)


def test_wrong_field_types_deep_in_a_batch_name_the_field() -> None:
    raw = msgpack.unpackb(GOOD, raw=False)
    raw["body"]["transitions"][1]["click"] = [1, 2.5]
    with pytest.raises(WireError, match=r"TransitionBatch\.transitions\[1\]\.click\[1\] must be int"):
        codec.decode(msgpack.packb(raw, use_bin_type=True))


def test_a_transition_whose_mask_does_not_fit_its_image_is_rejected() -> None:
    raw = msgpack.unpackb(GOOD, raw=False)
    raw["body"]["transitions"][0]["click_mask"] = b"\x00"
    with pytest.raises(WireError, match="click_mask is 1 bytes") as error:
        codec.decode(msgpack.packb(raw, use_bin_type=True))
    assert error.value.reason == "bad_field"


def test_a_batch_must_carry_the_instruction_images_it_refers_to() -> None:
    raw = msgpack.unpackb(GOOD, raw=False)
    raw["body"]["instructions"] = []
    with pytest.raises(WireError, match="instruction image the batch lacks") as error:
        codec.decode(msgpack.packb(raw, use_bin_type=True))
    assert error.value.reason == "bad_field"


def test_the_expected_type_is_enforced() -> None:
    with pytest.raises(WireError) as error:
        codec.decode(codec.encode(Ack("a", 0, 0, False)), TransitionBatch)
    assert error.value.reason == "wrong_type"


def test_the_size_limit_applies_before_parsing() -> None:
    with pytest.raises(WireError) as error:
        codec.decode(b"\xc1" * 101, max_bytes=100)
    assert error.value.reason == "too_large"


def test_random_bytes_always_give_a_wire_error_with_a_known_reason() -> None:
    rng = np.random.default_rng(0)
    for _ in range(2000):
        data = rng.bytes(int(rng.integers(0, 64)))
        with pytest.raises(WireError) as error:
            codec.decode(data)
        assert error.value.reason in codec.REASONS


def test_random_corruption_of_a_batch_gives_a_wire_error_or_the_same_type() -> None:
    rng = np.random.default_rng(1)
    for _ in range(500):
        data = bytearray(GOOD)
        data[int(rng.integers(len(data)))] = int(rng.integers(256))
        try:
            assert type(codec.decode(bytes(data))) is TransitionBatch
        except WireError as error:
            assert error.reason in codec.REASONS


def test_errors_quote_a_received_value_short_and_escaped() -> None:
    for data in (envelope(ACK, version="v" * 6_000_000), envelope(ACK, type_="\x1b[2J" + "t" * 10_000)):
        with pytest.raises(WireError) as caught:
            codec.decode(data, max_bytes=1 << 24)
        assert len(str(caught.value)) < 400 and "\x1b" not in str(caught.value)


@pytest.mark.parametrize("run_id", ["", "mallory/x-0badf00d", "a b", "x" * 129, "a*"])
def test_a_run_id_that_cannot_be_a_key_chunk_is_refused(run_id: str) -> None:
    envelope = msgpack.unpackb(codec.encode(TransitionBatch("ok-0badf00d", 0, ())))
    envelope["body"]["actor_run_id"] = run_id  # the replay acks on a key made of it
    with pytest.raises(WireError, match="actor_run_id is not 1 to 128") as caught:
        codec.decode(msgpack.packb(envelope), TransitionBatch)
    assert caught.value.reason == "bad_field"
