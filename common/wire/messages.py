"""Every message the services send over the bus (and write to logs), with the wire SCHEMA_VERSION."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SCHEMA_VERSION = 1
"""Bumped on any change to a message below; decoders accept this version only (docs/wire.md)."""

DIGEST_BYTES = 16
"""Length of an instruction image's blake2b digest."""


def _check(condition: bool, message: str, *args: object) -> None:
    """Raise ValueError(message.format(*args)) unless `condition`.

    The message is formatted only on failure: every decoded transition runs a dozen checks, and
    formatting them all was a tenth of the replay's decode.
    """
    if not condition:
        raise ValueError(message.format(*args))


MAX_ID = 128
"""Longest run id (actor_run_id, learner_run_id) a message may carry: ids go into keys and logs."""

_NOT_IN_KEYS = frozenset("*$/#?")


def _run_id(name: str, value: str) -> None:
    """A run id that can be one bus key chunk (common.wire.topics.name) and is short."""
    _check(
        0 < len(value) <= MAX_ID
        and not any(c in _NOT_IN_KEYS or not c.isprintable() or c.isspace() for c in value),
        "{} is not 1 to {} printable characters without spaces or * $ / # ?",
        name,
        MAX_ID,
    )


def _pixel(name: str, value: tuple[int, ...], height: int, width: int) -> None:
    _check(
        len(value) == 2 and 0 <= value[0] < height and 0 <= value[1] < width,
        "{} {} is not a (row, col) pixel of a {}x{} image",
        name,
        value,
        height,
        width,
    )


@dataclass(frozen=True, eq=False)
class InstructionImage:
    """One instruction image of an episode, sent once per batch that refers to it.

    Attributes:
        episode_id: the episode it was pushed in.
        digest: blake2b-128 of the raw (H, W, 3) uint8 image bytes (`convert.instruction_digest`).
        image: the raw image bytes, zstd-compressed (one frame).
    """

    episode_id: int
    digest: bytes
    image: bytes

    def __post_init__(self) -> None:
        _check(len(self.digest) == DIGEST_BYTES, "an instruction digest is {} bytes", DIGEST_BYTES)


@dataclass(frozen=True, eq=False)
class Transition:
    """One labelled step as training stores it: what the policy saw and what the expert answered.

    Attributes:
        episode_id: the actor's id of the episode (unique per actor_run_id).
        index: the step's index in its episode, 0 first.
        image_shape: (H, W, 3) of `image` and of the instruction image.
        image: the observed (H, W, 3) uint8 image, raw row-major bytes, zstd-compressed (one frame).
        instruction: digest of the top instruction image (an InstructionImage of the same batch and
            episode), or b"" for the empty stack (an all-zero image).
        phase: 0 break, 1 make.
        recolor: (from, to) palette indices of selective modification, or None.
        mode, rotation, translation, shape, color, button: the expert's label of the discrete heads.
        click, release: the expert's drawn (row, col) pixels (teacher forcing).
        click_mask, release_mask: every equally correct pixel, `np.packbits` of the (H, W) bool mask
            in row-major order (big-endian bit order, ceil(H*W/8) bytes).
        policy_version: the version of the policy that chose the action taken in this state.
        reward: the env's reward for that action.
        terminated, truncated, gave_up: how the episode ended at this step (all False mid-episode).
    """

    episode_id: int
    index: int
    image_shape: tuple[int, ...]
    image: bytes
    instruction: bytes
    phase: int
    recolor: tuple[int, ...] | None
    mode: int
    rotation: int
    translation: int
    shape: int
    color: int
    button: int
    click: tuple[int, ...]
    release: tuple[int, ...]
    click_mask: bytes
    release_mask: bytes
    policy_version: int
    reward: float
    terminated: bool
    truncated: bool
    gave_up: bool

    def __post_init__(self) -> None:
        _check(
            len(self.image_shape) == 3 and self.image_shape[2] == 3 and min(self.image_shape) > 0,
            "image_shape {} is not (H, W, 3)",
            self.image_shape,
        )
        height, width, _ = self.image_shape
        _check(self.index >= 0, "step index {} < 0", self.index)
        _check(self.phase in (0, 1), "phase {} is neither 0 (break) nor 1 (make)", self.phase)
        _check(len(self.instruction) in (0, DIGEST_BYTES), "instruction is b'' or {} bytes", DIGEST_BYTES)
        _check(self.recolor is None or len(self.recolor) == 2, "recolor {} is not (from, to)", self.recolor)
        _pixel("click", self.click, height, width)
        _pixel("release", self.release, height, width)
        packed = (height * width + 7) // 8
        for name in ("click_mask", "release_mask"):
            size = len(getattr(self, name))
            _check(
                size == packed, "{} is {} bytes, a packed {}x{} mask {}", name, size, height, width, packed
            )

    @property
    def last(self) -> bool:
        """Whether the episode ends with this step."""
        return self.terminated or self.truncated or self.gave_up


@dataclass(frozen=True, eq=False)
class TransitionBatch:
    """Transitions an actor sends in one message, numbered per (actor_run_id, seq).

    Attributes:
        actor_run_id: unique per actor process start (a resend keeps it; a restart takes a new one).
        seq: 0, 1, 2, ... per actor_run_id; a resend of an unacknowledged batch repeats its seq.
        transitions: the steps, in the order they were taken.
        instructions: every instruction image the transitions refer to, once each.
    """

    actor_run_id: str
    seq: int
    transitions: tuple[Transition, ...]
    instructions: tuple[InstructionImage, ...] = ()

    def __post_init__(self) -> None:
        _run_id("actor_run_id", self.actor_run_id)  # the ack goes to a key made of it
        _check(self.seq >= 0, "seq {} < 0", self.seq)
        _check_references(self.transitions, self.instructions)


def _check_references(
    transitions: tuple[Transition, ...], instructions: tuple[InstructionImage, ...]
) -> None:
    held = {(i.episode_id, i.digest) for i in instructions}
    _check(len(held) == len(instructions), "an instruction image is sent twice")
    for t in transitions:
        _check(
            not t.instruction or (t.episode_id, t.instruction) in held,
            "transition {}/{} refers to an instruction image the batch lacks",
            t.episode_id,
            t.index,
        )


@dataclass(frozen=True, eq=False)
class Ack:
    """The replay's answer to one TransitionBatch.

    Attributes:
        actor_run_id, seq: the batch acknowledged.
        accepted: transitions stored from it (0 for a duplicate).
        duplicate: the batch had been received before (the actor resent it); nothing was stored.
    """

    actor_run_id: str
    seq: int
    accepted: int
    duplicate: bool


@dataclass(frozen=True, eq=False)
class WeightsAnnouncement:
    """A new policy version exists; fetch it from the `weights_latest` queryable.

    Attributes:
        learner_run_id: unique per learner process start.
        policy_version: publications, monotonic across restarts: 0 is the initial weights, each later
            publication the next integer; a restarted learner publishes its restored weights under the
            next version after the highest it ever published, so a version names one set of weights.
        nbytes: size of the encoded Weights message, so a receiver can size its decode limit.
    """

    learner_run_id: str
    policy_version: int
    nbytes: int


@dataclass(frozen=True, eq=False)
class Weights:
    """The policy's parameters: raw tensors with dtype and shape, never pickled.

    Attributes:
        learner_run_id, policy_version: as in WeightsAnnouncement.
        tensors: state-dict name -> array (numeric dtypes only; bfloat16 travels as float32).
        config: the policy's PolicyConfig as JSON, so a receiver can build the matching model.
    """

    learner_run_id: str
    policy_version: int
    config: str
    tensors: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _run_id("learner_run_id", self.learner_run_id)  # logged by every receiver

    @property
    def nbytes(self) -> int:
        """Bytes of tensor data."""
        return sum(int(t.nbytes) for t in self.tensors.values())


@dataclass(frozen=True, eq=False)
class SampleRequest:
    """The learner asks the replay for `count` transitions drawn uniformly.

    Attributes:
        learner_run_id: who asks (for the replay's logs and metrics).
        count: transitions wanted (>= 1).
    """

    learner_run_id: str
    count: int

    def __post_init__(self) -> None:
        _run_id("learner_run_id", self.learner_run_id)
        _check(self.count >= 1, "count {} < 1", self.count)


@dataclass(frozen=True, eq=False)
class SampleBatch:
    """The replay's answer to a SampleRequest.

    Attributes:
        transitions: the draws (empty while the replay holds nothing).
        instructions: the instruction images they refer to, once each.
        replay_size: transitions the replay held when it drew.
        inserted_total: transitions the replay had ever stored.
    """

    transitions: tuple[Transition, ...]
    instructions: tuple[InstructionImage, ...]
    replay_size: int
    inserted_total: int

    def __post_init__(self) -> None:
        _check_references(self.transitions, self.instructions)


@dataclass(frozen=True, eq=False)
class EvalReport:
    """The evaluator's result for one policy version: the paper's metric means.

    Attributes:
        learner_run_id, policy_version: the weights evaluated.
        dataset: the dataset name (e.g. "rc-4") and split, as "rc-4/test".
        episodes: episodes evaluated.
        f1b, f1e, f1a, aed: means over the episodes (docs/metrics.md).
    """

    learner_run_id: str
    policy_version: int
    dataset: str
    episodes: int
    f1b: float
    f1e: float
    f1a: float
    aed: float


@dataclass(frozen=True, eq=False)
class Heartbeat:
    """A service's periodic status, for `instructionet up`'s live progress (telemetry: may drop).

    Attributes:
        role: "actor", "replay", "learner", "evaluator", ...
        name: the instance's name, unique per role within a run.
        run_id: unique per process start.
        unix_time: seconds since the epoch when sent.
        policy_version: the newest policy version the service holds (-1: none yet).
        figures: a few named numbers in base units (e.g. "transitions_total", "steps_per_second").
    """

    role: str
    name: str
    run_id: str
    unix_time: float
    policy_version: int
    figures: dict[str, float] = field(default_factory=dict)


SIGNATURE_BYTES = 64
"""Length of an Ed25519 signature."""


@dataclass(frozen=True, eq=False)
class Signed:
    """Another message's wire bytes with its sender's signature (common/wire/signing.py).

    Attributes:
        signer: the name of the key that signed (its role: its leading letters, e.g. "actor0": actor).
        signature: Ed25519 over a context string and the blake2b-256 digest of `body`.
        body: the inner message, as `encode` made it.
    """

    signer: str
    signature: bytes
    body: bytes

    def __post_init__(self) -> None:
        _check(len(self.signature) == SIGNATURE_BYTES, "a signature is {} bytes", SIGNATURE_BYTES)


MESSAGES: tuple[type, ...] = (
    InstructionImage,
    Transition,
    TransitionBatch,
    Ack,
    WeightsAnnouncement,
    Weights,
    SampleRequest,
    SampleBatch,
    EvalReport,
    Heartbeat,
    Signed,
)
"""Every type that can travel as a top-level message; its class name is its wire type tag."""
