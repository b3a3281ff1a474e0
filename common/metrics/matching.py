"""Assembly matching: the single rigid transform that aligns the most bricks, found by hashed voting."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from common.bricks.catalog import shape_by_id
from common.bricks.rotations import inverse_rigid
from common.scene.assembly import Assembly

POSITION_TOLERANCE = 1.0
"""LDU: matched bricks' origins agree within this distance (LTRON's value)."""
ANGLE_TOLERANCE = 0.08
"""Radians: matched bricks' orientations agree within this angle, modulo the shape's symmetries."""


@dataclass(frozen=True)
class Matching:
    """A one-to-one map from predicted to target instance ids under one rigid transform.

    Attributes:
        pairs: predicted id -> target id.
        transform: 4x4 rigid transform applied to the prediction (identity if nothing matched).
    """

    pairs: dict[int, int] = field(default_factory=dict)
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __len__(self) -> int:
        return len(self.pairs)


def _symmetries(class_id: int) -> np.ndarray:
    return shape_by_id(class_id).symmetry_rotations


def poses_match(class_id: int, a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two poses of one shape coincide within tolerance, modulo the shape's symmetry set."""
    if np.linalg.norm(a[:3, 3] - b[:3, 3]) > POSITION_TOLERANCE:
        return False
    rel = a[:3, :3].T @ b[:3, :3]
    cos_limit = 1.0 + 2.0 * np.cos(ANGLE_TOLERANCE)  # the trace of a rotation by the tolerance angle
    for sym in _symmetries(class_id):
        if np.trace(sym.T @ rel) >= cos_limit - 1e-9:
            return True
    return False


_IDENTITY = np.eye(4)
_Key = tuple[int, int, int, int, int]
"""(shape, colour, cell x, cell y, cell z)."""
_OFFSETS = [(0, 0, 0)] + [
    (x, y, z) for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1) if x or y or z
]


def _cells(positions: np.ndarray) -> list[list[int]]:
    # Cells twice the tolerance wide: a match lies in the 3x3x3 block of cells around a key.
    cells: list[list[int]] = np.floor(positions / (2 * POSITION_TOLERANCE)).astype(np.int64).tolist()
    return cells


def _target_index(target: Assembly, gs: np.ndarray) -> dict[_Key, list[int]]:
    """Targets hashed by (shape, colour, position cell), built once per matching."""
    index: dict[_Key, list[int]] = defaultdict(list)
    for g, (x, y, z) in zip(gs.tolist(), _cells(target.pose[gs, :3, 3]), strict=True):
        index[(int(target.shape[g]), int(target.color[g]), x, y, z)].append(g)
    return index


def _greedy(
    pred: Assembly, target: Assembly, t: np.ndarray, ps: np.ndarray, index: dict[_Key, list[int]]
) -> dict[int, int]:
    """One-to-one pairs under transform t, each target used once, looked up in the target index."""
    moved = np.einsum("ij,njk->nik", t, pred.pose[ps])
    used: set[int] = set()
    pairs: dict[int, int] = {}
    for k, (p, (x, y, z)) in enumerate(zip(ps.tolist(), _cells(moved[:, :3, 3]), strict=True)):
        shape, color = int(pred.shape[p]), int(pred.color[p])
        # The brick's own cell first: on the lattice that is where its match is.
        for dx, dy, dz in _OFFSETS:
            bucket = index.get((shape, color, x + dx, y + dy, z + dz))
            found = (
                next(
                    (g for g in bucket if g not in used and poses_match(shape, moved[k], target.pose[g])),
                    None,
                )
                if bucket
                else None
            )
            if found is not None:
                used.add(found)
                pairs[p] = found
                break
    return pairs


def _candidate_transforms(
    pred: Assembly, target: Assembly, ps: np.ndarray, gs: np.ndarray
) -> list[tuple[int, np.ndarray]]:
    """(votes, transform) proposed by same-(shape, colour) pairs, most-voted first.

    Each predicted brick votes once per transform, so the votes bound the matches a transform can get.
    All pair transforms of one kind are computed in one einsum and counted with np.unique.
    """
    keys, transforms = [], []
    kinds_g = np.stack([target.shape[gs], target.color[gs]], axis=1)
    for shape_id, color_id in np.unique(np.stack([pred.shape[ps], pred.color[ps]], axis=1), axis=0).tolist():
        p_ids = ps[(pred.shape[ps] == shape_id) & (pred.color[ps] == color_id)]
        g_ids = gs[(kinds_g[:, 0] == shape_id) & (kinds_g[:, 1] == color_id)]
        if len(g_ids) == 0:
            continue
        sym = np.tile(np.eye(4), (len(_symmetries(shape_id)), 1, 1))
        sym[:, :3, :3] = _symmetries(shape_id)
        inv_p = np.stack([inverse_rigid(pred.pose[i]) for i in p_ids.tolist()])
        # t[a, b, s] = target_pose[b] @ S[s] @ inverse(pred_pose[a])
        t = np.einsum("bij,sjk,akl->absil", target.pose[g_ids], sym, inv_p).reshape(len(p_ids), -1, 4, 4)
        # Quantise: lattice poses give exact keys; the 1-LDU grid absorbs float dust.
        q = np.concatenate(
            [
                np.round(t[..., :3, :3] * 1000).reshape(*t.shape[:2], 9),
                np.round(t[..., :3, 3]).reshape(*t.shape[:2], 3),
            ],
            axis=-1,
        ).astype(np.int64)
        owner = np.broadcast_to(p_ids[:, None, None], (*q.shape[:2], 1))
        keys.append(np.concatenate([owner, q], axis=-1).reshape(-1, 13))
        transforms.append(t.reshape(-1, 4, 4))
    if not keys:
        return []
    all_keys, all_t = np.concatenate(keys), np.concatenate(transforms)
    # One vote per (predicted brick, transform): dedupe with the owner column, then count without it.
    owned, first = np.unique(all_keys, axis=0, return_index=True)
    uniq, inverse, counts = np.unique(owned[:, 1:], axis=0, return_inverse=True, return_counts=True)
    example = np.zeros(len(uniq), np.int64)
    example[inverse.ravel()] = first
    order = np.argsort(-counts, kind="stable")
    return [(int(counts[i]), all_t[example[i]]) for i in order.tolist()]


def _preference(t: np.ndarray, pairs: dict[int, int]) -> tuple[bool, int]:
    """Tie-break key between transforms that match equally many bricks (smaller wins).

    The identity first, then the transform that keeps the oldest (lowest-id) predicted brick in
    place, so a newly added brick never moves the frame the rest of the assembly is judged in.
    """
    return (bool(np.abs(t - _IDENTITY).max() > 1e-6), min(pairs))


def match_assemblies(
    pred: Assembly,
    target: Assembly,
    transform: np.ndarray | None = None,
    exclude_pred: set[int] | frozenset[int] = frozenset(),
    exclude_target: set[int] | frozenset[int] = frozenset(),
    tie_break: bool = True,
) -> Matching:
    """The rigid transform aligning the most (shape, colour, pose) pairs, and its one-to-one pairs.

    Args:
        transform: evaluate only this transform (e.g. the identity, as the expert does).
        exclude_pred, exclude_target: instance ids to leave out (used by the edit distance).
        tie_break: resolve ties between equally good transforms (identity, then lowest id) rather
            than keeping the first found; the edit distance's later rounds skip it for speed.

    Candidates come from voting: every same-kind pair and symmetry proposes
    T = pose_target @ S @ inverse(pose_pred); candidates are verified by greedy matching against a
    position hash, most-voted first, until the votes left cannot beat the best. Ties go to the
    identity, then to the transform that matches the lowest predicted id. This replaces LTRON's
    O(N^2) loop that rebuilt a KD-tree per candidate.
    """
    ps = np.array([i for i in pred.instance_ids.tolist() if i not in exclude_pred], dtype=np.int64)
    gs = np.array([i for i in target.instance_ids.tolist() if i not in exclude_target], dtype=np.int64)
    if len(ps) == 0 or len(gs) == 0:
        return Matching({}, np.eye(4) if transform is None else transform)
    index = _target_index(target, gs)
    if transform is not None:
        return Matching(_greedy(pred, target, transform, ps, index), transform)
    best, best_key = Matching({}, np.eye(4)), (True, 0)
    for votes, t in _candidate_transforms(pred, target, ps, gs):
        if votes < len(best) or (votes == len(best) and (not tie_break or not best_key[0])):
            break  # votes bound the matches; a tie cannot beat an identity best (or is not wanted)
        pairs = _greedy(pred, target, t, ps, index)
        if not pairs:
            continue
        key = _preference(t, pairs)
        if len(pairs) > len(best) or (len(pairs) == len(best) and key < best_key):
            best, best_key = Matching(pairs, t), key
    return best
