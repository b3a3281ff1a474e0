"""The one checkpoint: one schema for the learner service and the Trainer, written atomically, never pickled.

A checkpoint is two files in one folder: `checkpoint.pt`, the `Body` (tensors and plain values) loaded
with ``torch.load(weights_only=True)``, and `state.msgpack` (plain data: what else the writer restores,
such as the Trainer's replay store, rollout pool and numpy generators). Each file is written to a
temporary name and renamed; `checkpoint.pt` goes last and names the token of the `state.msgpack` it
belongs to, so a crash between the two renames is detected at load instead of resuming from a
mismatched pair. Format 1 checkpoints (the Trainer's and the learner's schemas before there was one)
are read into the same `Body`.
"""

from __future__ import annotations

import dataclasses
import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import torch

from common.errors import InstructioNetError

FORMAT = 2
WEIGHTS = "checkpoint.pt"
STATE = "state.msgpack"
KINDS = ("train", "learner")
"""Who wrote it: the one-process Trainer (`instructionet train`) or the learner service."""


class CheckpointError(InstructioNetError, ValueError):
    """A missing, corrupt, foreign or mismatched checkpoint."""


@dataclass(frozen=True)
class Body:
    """What `checkpoint.pt` holds.

    Attributes:
        kind: one of KINDS.
        preset: the training preset's name, or None for a config of no preset.
        train_config: `TrainConfig.as_dict()`.
        policy_config: `PolicyConfig.as_dict()`.
        model: the model's state dict.
        optimizer: the optimiser's state dict.
        counters: train_steps, samples and policy_version (versions count publications), and the
            writer's own (the Trainer's frames, epochs, episodes).
        rng: the torch RNG state.
    """

    kind: str
    preset: str | None
    train_config: dict[str, Any]
    policy_config: dict[str, Any]
    model: dict[str, Any]
    optimizer: dict[str, Any]
    counters: dict[str, int]
    rng: torch.Tensor


@dataclass(frozen=True)
class Checkpoint:
    """What `load` returns: the body and, when asked for, the plain state."""

    body: Body
    state: dict[str, Any] | None


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` so that a crash leaves the old file or the new one: fsync, then rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def save(folder: str | Path, body: Body, state: dict[str, Any]) -> None:
    """Write both files atomically (state first, then the body that names it)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(8)
    write_atomic(
        folder / STATE, msgpack.packb({"format": FORMAT, "token": token, **state}, use_bin_type=True)
    )
    tmp = folder / f".{WEIGHTS}.tmp"
    torch.save({"format": FORMAT, "state_token": token, **dataclasses.asdict(body)}, tmp)
    with open(tmp, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, folder / WEIGHTS)


def load(folder: str | Path, with_state: bool = True) -> Checkpoint:
    """Read a checkpoint folder (or a checkpoint.pt path) of either kind; never unpickles code.

    Raises:
        CheckpointError: missing files, a corrupt or foreign file, an unknown format or schema, or a
            state file that is not the one the body was written with.
    """
    path = Path(folder)
    folder = path.parent if path.name == WEIGHTS else path
    weights_path = folder / WEIGHTS
    if not weights_path.is_file():
        raise CheckpointError(f"{weights_path}: no checkpoint there")
    try:
        raw = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or pickled-code files
        raise CheckpointError(
            f"{weights_path}: not a readable checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(raw, dict) or raw.get("format") not in (1, FORMAT):
        found = raw.get("format") if isinstance(raw, dict) else type(raw).__name__
        raise CheckpointError(
            f"{weights_path}: not an InstructioNet checkpoint of format 1 or {FORMAT} (found {found!r})"
        )
    body = _body(raw, weights_path)
    if not with_state:
        return Checkpoint(body, None)
    state_path = folder / STATE
    try:
        state = msgpack.unpackb(state_path.read_bytes(), raw=False, strict_map_key=False)
    except FileNotFoundError:
        raise CheckpointError(f"{state_path}: missing (the weights need it to resume)") from None
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise CheckpointError(f"{state_path}: corrupt ({exc})") from None
    if not isinstance(state, dict) or state.get("token") != raw.get("state_token"):
        raise CheckpointError(
            f"{state_path}: not the state written with {weights_path} (an interrupted save?)"
        )
    if raw["format"] == 1 and body.kind == "train":  # format 1 kept the Trainer's state at the top
        state = {"state": {k: v for k, v in state.items() if k not in ("format", "token")}}
    return Checkpoint(body, state)


def _body(raw: dict[str, Any], where: Path) -> Body:
    """The Body of a checkpoint.pt of format 2, or of either format 1 schema."""
    if raw["format"] == 1:
        if "kind" not in raw and "learner_steps" in raw:  # the Trainer's format 1
            raw = {
                **raw,
                "kind": "train",
                "preset": None,
                "counters": {**raw["counters"], "policy_version": raw["policy_version"]},
            }
        raw = {**raw, "rng": raw.get("torch_rng")}
    names = [f.name for f in dataclasses.fields(Body)]
    missing = [name for name in names if name not in raw]
    if missing or raw.get("kind") not in KINDS:
        schema = "format 1 (Trainer or learner)" if raw["format"] == 1 else f"format {FORMAT}"
        raise CheckpointError(
            f"{where}: not a checkpoint of the {schema} schema {{{', '.join(names)}}}: "
            f"kind {raw.get('kind')!r}, missing {missing}"
        )
    counters = raw["counters"]
    if not isinstance(counters, dict) or not {"train_steps", "samples", "policy_version"} <= set(counters):
        raise CheckpointError(f"{where}: its counters lack train_steps, samples or policy_version")
    bad = {k: v for k, v in counters.items() if isinstance(v, bool) or not isinstance(v, int) or v < 0}
    if bad:
        raise CheckpointError(f"{where}: counters must be integers >= 0, got {bad}")
    return Body(**{name: raw[name] for name in names})
