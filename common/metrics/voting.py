"""Candidate rigid transforms for matching: every same-kind brick pair votes, counted by a 64-bit key."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from common.bricks.rotations import inverse_rigid
from common.errors import InstructioNetError
from common.scene.assembly import Assembly

MAX_PROPOSALS = 8_000_000
"""Votes one matching may cast: sum over (shape, colour) of predicted x target bricks x symmetries.

About 30 bytes each while counting; a 5,000-brick vehicle grid casts under a million, a wall of 5,000
identical bricks about 50 million, which is refused.
"""
_CHUNK = 1 << 18
"""Transforms computed at once (32 MB of 4x4 matrices)."""
_MIX = np.random.default_rng(20240917).integers(1, 2**62, size=12, dtype=np.int64) | 1
"""Odd multipliers that mix a quantised transform's 12 integers into one key (wrapping arithmetic)."""


class MatchingTooLarge(InstructioNetError, ValueError):
    """Two assemblies whose candidate transforms exceed MAX_PROPOSALS."""


def transform_keys(t: np.ndarray) -> np.ndarray:
    """One int64 key per 4x4 transform: rotation to 1e-3, translation to 1 LDU.

    Lattice poses give exact keys and the rounding absorbs float dust; two different transforms that
    share a key (odds about 1e-12 for a million votes) only pool their votes, which still bound matches.
    """
    q = np.concatenate(
        [np.round(t[..., :3, :3] * 1000).reshape(-1, 9), np.round(t[..., :3, 3]).reshape(-1, 3)], axis=1
    ).astype(np.int64)
    keys: np.ndarray = q @ _MIX
    return keys


@dataclass(frozen=True)
class _Kind:
    """The bricks of one (shape, colour) on both sides and the rotations their pairs vote with."""

    offset: int
    p_ids: np.ndarray
    g_ids: np.ndarray
    rotations: np.ndarray  # (K, 4, 4), identity first

    @property
    def size(self) -> int:
        return len(self.p_ids) * len(self.g_ids) * len(self.rotations)


@dataclass(frozen=True)
class Candidate:
    """A transform proposed by `votes` (predicted, target, rotation) triples.

    Attributes:
        order: with `shape_order`, where LTRON's search first proposes it; else 0.
    """

    votes: int
    transform: np.ndarray
    order: int = 0


_NEVER = np.iinfo(np.int64).max


def candidates(
    pred: Assembly,
    target: Assembly,
    ps: np.ndarray,
    gs: np.ndarray,
    rotations_of: Callable[[int], np.ndarray],
    shape_order: dict[int, int] | None = None,
) -> Iterator[Candidate]:
    """Candidate transforms T = pose_target @ R @ inverse(pose_pred), most-voted first.

    Each same-(shape, colour) pair votes once per rotation R of `rotations_of(shape)`; a transform's
    votes bound the bricks it can match when R ranges over every relative rotation the pose test
    accepts. Among equal votes the identity comes first.

    Args:
        shape_order: propose only transforms that some pair gives with R = identity, as LTRON
            proposes from raw poses (the other rotations' votes still count for the bound), and give
            each the position of its first proposal in LTRON's loop: shapes in this order, then
            predicted id, then target id.

    Raises:
        MatchingTooLarge: more than MAX_PROPOSALS votes.
    """
    kinds = _kinds(pred, target, ps, gs, rotations_of)
    total = sum(k.size for k in kinds)
    if total > MAX_PROPOSALS:
        raise MatchingTooLarge(
            f"matching needs {total} candidate transforms (same-kind brick pairs x symmetries), "
            f"more than the limit of {MAX_PROPOSALS}; too many bricks share one shape and colour"
        )
    if not total:
        return
    keys = np.empty(total, np.int64)
    for kind in kinds:
        n = len(kind.g_ids) * len(kind.rotations)
        right = np.einsum("bij,sjk->bsik", target.pose[kind.g_ids], kind.rotations).reshape(n, 4, 4)
        rows = max(1, _CHUNK // n)
        for start in range(0, len(kind.p_ids), rows):
            inv_p = np.stack([inverse_rigid(pred.pose[i]) for i in kind.p_ids[start : start + rows].tolist()])
            t = right[None] @ inv_p[:, None]  # t[a, b * K + s]
            lo = kind.offset + start * n
            keys[lo : lo + t.shape[0] * n] = transform_keys(t)
    if shape_order is None:
        order = np.argsort(keys, kind="stable")
        rank = np.zeros(total, np.int64)
    else:
        rank = _search_positions(pred, target, kinds, total, shape_order)
        order = np.lexsort((rank, keys))  # within a key, its first raw proposal leads
    sorted_keys = keys[order]
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    counts = np.diff(np.r_[starts, total])
    first = order[starts]
    keep = rank[first] < _NEVER  # keys with no raw proposal are never proposed
    starts, counts, first = starts[keep], counts[keep], first[keep]
    group_keys = sorted_keys[starts]
    identity = transform_keys(np.eye(4)[None])[0]
    for i in np.lexsort((group_keys != identity, -counts)).tolist():
        example = int(first[i])
        yield Candidate(int(counts[i]), _decode(pred, target, kinds, example), int(rank[example]))


def _search_positions(
    pred: Assembly, target: Assembly, kinds: list[_Kind], total: int, shape_order: dict[int, int]
) -> np.ndarray:
    """Per vote, its place in LTRON's (shape, predicted id, target id) loop; _NEVER unless R = identity."""
    span = max(len(pred.shape), len(target.shape))
    rank = np.full(total, _NEVER, np.int64)
    for kind in kinds:
        shape = int(pred.shape[kind.p_ids[0]])
        place = (shape_order[shape] * span + kind.p_ids[:, None]) * span + kind.g_ids[None, :]
        k = len(kind.rotations)
        rank[kind.offset : kind.offset + kind.size : k] = place.ravel()
    return rank


def _kinds(
    pred: Assembly,
    target: Assembly,
    ps: np.ndarray,
    gs: np.ndarray,
    rotations_of: Callable[[int], np.ndarray],
) -> list[_Kind]:
    out = []
    offset = 0
    kinds_g = np.stack([target.shape[gs], target.color[gs]], axis=1)
    for shape_id, color_id in np.unique(np.stack([pred.shape[ps], pred.color[ps]], axis=1), axis=0).tolist():
        g_ids = gs[(kinds_g[:, 0] == shape_id) & (kinds_g[:, 1] == color_id)]
        if not len(g_ids):
            continue
        p_ids = ps[(pred.shape[ps] == shape_id) & (pred.color[ps] == color_id)]
        rotations = np.tile(np.eye(4), (len(rotations_of(shape_id)), 1, 1))
        rotations[:, :3, :3] = rotations_of(shape_id)
        out.append(_Kind(offset, p_ids, g_ids, rotations))
        offset += out[-1].size
    return out


def _decode(pred: Assembly, target: Assembly, kinds: list[_Kind], index: int) -> np.ndarray:
    """The transform of one vote, from its flat index (transforms are not kept, only their keys)."""
    kind = next(k for k in reversed(kinds) if k.offset <= index)
    per_pred = len(kind.g_ids) * len(kind.rotations)
    a, rest = divmod(index - kind.offset, per_pred)
    b, s = divmod(rest, len(kind.rotations))
    t: np.ndarray = target.pose[kind.g_ids[b]] @ kind.rotations[s] @ inverse_rigid(pred.pose[kind.p_ids[a]])
    return t
