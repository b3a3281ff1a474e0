"""Every key expression the services use, built here only, under inet/<run>/... (docs/wire.md)."""

from __future__ import annotations

import zlib

ROOT = "inet"

_FORBIDDEN = frozenset("*$/#?")


def name(kind: str, value: str) -> str:
    """`value` as one key chunk: non-empty, printable, no spaces and none of * $ / # ?.

    Raises:
        ValueError: naming `kind` (e.g. "run") and what is wrong with `value`.
    """
    if not isinstance(value, str) or not value:
        raise ValueError(f"a {kind} name must be a non-empty string, got {value!r}")
    bad = sorted({c for c in value if c in _FORBIDDEN or not c.isprintable() or c.isspace()})
    if bad:
        raise ValueError(f"{kind} name {value!r} may not contain {' '.join(repr(c) for c in bad)}")
    return value


def _key(run: str, *chunks: str) -> str:
    return "/".join((ROOT, name("run", run), *chunks))


MAX_SHARDS = 64
"""Replay shards a run may have: a shard is a process, and the learner asks each of them every step."""


def shard_chunk(shard: int) -> str:
    """A replay shard's index as a key chunk (0 .. MAX_SHARDS - 1).

    Raises:
        ValueError: not an int in that range.
    """
    if type(shard) is not int or not 0 <= shard < MAX_SHARDS:
        raise ValueError(f"a replay shard is an int in 0..{MAX_SHARDS - 1}, got {shard!r}")
    return str(shard)


def check_shards(shards: int) -> int:
    """A run's replay shard count, checked: an int in 1..MAX_SHARDS.

    Raises:
        ValueError: anything else.
    """
    if type(shards) is not int or not 1 <= shards <= MAX_SHARDS:
        raise ValueError(f"replay shards must be an int in 1..{MAX_SHARDS}, got {shards!r}")
    return shards


def shard_of(actor_run_id: str, shards: int) -> int | None:
    """The replay shard an actor sends to: None for an unsharded run (one replay), else a stable hash.

    Keyed by the actor's run id (crc32, the same in every process), so one actor's batches and their
    resends all reach one shard, and the actors spread over the shards.

    Raises:
        ValueError: shards outside 1..MAX_SHARDS.
    """
    return None if check_shards(shards) == 1 else zlib.crc32(actor_run_id.encode()) % shards


def transitions(run: str, shard: int | None = None) -> str:
    """Actors publish TransitionBatch here (reliable); the replay (of that shard) subscribes.

    An unsharded run's key has no shard chunk: `inet/<run>/transitions`; shard k's is `.../transitions/k`.
    """
    return _key(run, "transitions") if shard is None else _key(run, "transitions", shard_chunk(shard))


def acks(run: str, actor_run_id: str) -> str:
    """The replay publishes each Ack to the actor that sent the batch (reliable)."""
    return _key(run, "acks", name("actor_run_id", actor_run_id))


def weights(run: str) -> str:
    """The learner publishes each new Weights here (reliable)."""
    return _key(run, "weights", "data")


def weights_announce(run: str) -> str:
    """The learner publishes a WeightsAnnouncement per new version (reliable, small)."""
    return _key(run, "weights", "announce")


def weights_latest(run: str) -> str:
    """Queryable (the learner): answers any payload with the newest Weights."""
    return _key(run, "weights", "latest")


def sample(run: str, shard: int | None = None) -> str:
    """Queryable (the replay of that shard): answers a SampleRequest with a SampleBatch.

    `inet/<run>/replay/sample` unsharded; shard k's is `.../replay/sample/k`.
    """
    return (
        _key(run, "replay", "sample") if shard is None else _key(run, "replay", "sample", shard_chunk(shard))
    )


def eval_reports(run: str) -> str:
    """The evaluator publishes an EvalReport per policy version evaluated (reliable)."""
    return _key(run, "eval", "reports")


def status(run: str, role: str, instance: str) -> str:
    """A service's Heartbeat (telemetry: may drop)."""
    return _key(run, "status", name("role", role), name("instance", instance))


def status_all(run: str) -> str:
    """Matches every service's status key of the run."""
    return _key(run, "status", "**")


def liveliness(run: str, role: str, instance: str) -> str:
    """A service's liveliness token: present while its session is open."""
    return _key(run, "alive", name("role", role), name("instance", instance))


def liveliness_all(run: str, role: str | None = None) -> str:
    """Matches the liveliness tokens of the run (of one role, if given)."""
    return _key(run, "alive", "**") if role is None else _key(run, "alive", name("role", role), "*")


def parse_liveliness(run: str, key: str) -> tuple[str, str]:
    """(role, instance) of a liveliness key of `run`.

    Raises:
        ValueError: `key` is not a liveliness key of `run`.
    """
    prefix = _key(run, "alive") + "/"
    parts = key[len(prefix) :].split("/") if key.startswith(prefix) else []
    if len(parts) != 2 or not all(parts):
        raise ValueError(f"{key!r} is not a liveliness key of run {run!r}")
    return parts[0], parts[1]


_KINDS = {
    "transitions": "transitions",
    "acks": "acks",
    "weights/data": "weights",
    "weights/announce": "weights_announce",
    "weights/latest": "weights_latest",
    "replay/sample": "sample",
    "eval/reports": "eval_reports",
    "status": "status",
}
KINDS = (*dict.fromkeys(_KINDS.values()), "other")
"""Every value `kind` returns: a bounded label set for bus metrics."""


def kind(key: str) -> str:
    """The kind of a key of any run ("transitions", "acks", "weights", "sample", ...; else "other")."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        return "other"
    return _KINDS.get("/".join(parts[2:4]), _KINDS.get(parts[2], "other"))
