"""Checkpoints that describe themselves, are written atomically, and load without executing pickle.

A checkpoint is two files in one folder: `checkpoint.pt` (tensors and plain values: the model and
policy configs, the weights, the optimiser, the counters, the torch RNG state, the policy version),
loaded with ``torch.load(weights_only=True)``, and `state.msgpack` (the replay store, the rollout pool
and the numpy generators: plain data, msgpack). Each file is written to a temporary name and renamed;
`checkpoint.pt` goes last and names the token of the `state.msgpack` it belongs to, so a crash between
the two renames is detected at load instead of resuming from a mismatched pair.
"""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import torch

from common.errors import InstructioNetError

FORMAT = 1
WEIGHTS = "checkpoint.pt"
STATE = "state.msgpack"


class CheckpointError(InstructioNetError, ValueError):
    """A missing, corrupt, foreign or mismatched checkpoint."""


@dataclass(frozen=True)
class Checkpoint:
    """What `load` returns: the tensor part and, when asked for, the plain state."""

    weights: dict[str, Any]
    state: dict[str, Any] | None


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` so that a crash leaves the old file or the new one: fsync, then rename."""
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def save(folder: str | Path, weights: dict[str, Any], state: dict[str, Any]) -> None:
    """Write both files atomically (state first, then the weights that name it)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    token = secrets.token_hex(8)
    write_atomic(
        folder / STATE, msgpack.packb({"format": FORMAT, "token": token, **state}, use_bin_type=True)
    )
    tmp = folder / f".{WEIGHTS}.tmp"
    torch.save({"format": FORMAT, "state_token": token, **weights}, tmp)
    with open(tmp, "rb+") as handle:
        os.fsync(handle.fileno())
    os.replace(tmp, folder / WEIGHTS)


def load(folder: str | Path, with_state: bool = True) -> Checkpoint:
    """Read a checkpoint folder (or a checkpoint.pt path); never unpickles code.

    Raises:
        CheckpointError: missing files, a corrupt or foreign file, a newer format, or a state file
            that is not the one the weights were written with.
    """
    path = Path(folder)
    folder = path.parent if path.name == WEIGHTS else path
    weights_path = folder / WEIGHTS
    if not weights_path.is_file():
        raise CheckpointError(f"{weights_path}: no checkpoint there")
    try:
        weights = torch.load(weights_path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for corrupt or pickled-code files
        raise CheckpointError(
            f"{weights_path}: not a readable checkpoint ({type(exc).__name__}: {exc})"
        ) from None
    if not isinstance(weights, dict) or weights.get("format") != FORMAT:
        raise CheckpointError(f"{weights_path}: not an InstructioNet checkpoint of format {FORMAT}")
    if not with_state:
        return Checkpoint(weights, None)
    state_path = folder / STATE
    try:
        state = msgpack.unpackb(state_path.read_bytes(), raw=False, strict_map_key=False)
    except FileNotFoundError:
        raise CheckpointError(f"{state_path}: missing (the weights need it to resume)") from None
    except (ValueError, msgpack.ExtraData, msgpack.FormatError, msgpack.StackError) as exc:
        raise CheckpointError(f"{state_path}: corrupt ({exc})") from None
    if not isinstance(state, dict) or state.get("token") != weights.get("state_token"):
        raise CheckpointError(
            f"{state_path}: not the state written with {weights_path} (an interrupted save?)"
        )
    return Checkpoint(weights, state)
