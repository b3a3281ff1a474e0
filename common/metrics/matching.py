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


def _position_key(position: np.ndarray) -> tuple[int, int, int]:
    x, y, z = np.floor(position / (2 * POSITION_TOLERANCE)).astype(int).tolist()
    return x, y, z


def _greedy(
    pred: Assembly, target: Assembly, t: np.ndarray, allowed_p: np.ndarray, allowed_g: np.ndarray
) -> dict[int, int]:
    """One-to-one pairs under transform t, each target used once, via a position hash of the targets."""
    buckets: dict[tuple[int, int, int], list[int]] = defaultdict(list)
    for g in allowed_g.tolist():
        buckets[_position_key(target.pose[g, :3, 3])].append(g)
    used: set[int] = set()
    pairs: dict[int, int] = {}
    for p in allowed_p.tolist():
        moved = t @ pred.pose[p]
        kx, ky, kz = _position_key(moved[:3, 3])
        # Cells are twice the tolerance wide, so a match lies in the 3x3x3 block around the key.
        near = (
            g
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            for dz in (-1, 0, 1)
            for g in buckets.get((kx + dx, ky + dy, kz + dz), ())
        )
        for g in near:
            if g in used or target.shape[g] != pred.shape[p] or target.color[g] != pred.color[p]:
                continue
            if poses_match(int(pred.shape[p]), moved, target.pose[g]):
                used.add(g)
                pairs[p] = g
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
    return (not np.allclose(t, np.eye(4), atol=1e-6), min(pairs))


def match_assemblies(
    pred: Assembly,
    target: Assembly,
    transform: np.ndarray | None = None,
    exclude_pred: set[int] | frozenset[int] = frozenset(),
    exclude_target: set[int] | frozenset[int] = frozenset(),
) -> Matching:
    """The rigid transform aligning the most (shape, colour, pose) pairs, and its one-to-one pairs.

    Args:
        transform: evaluate only this transform (e.g. the identity, as the expert does).
        exclude_pred, exclude_target: instance ids to leave out (used by the edit distance).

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
    if transform is not None:
        return Matching(_greedy(pred, target, transform, ps, gs), transform)
    best, best_key = Matching({}, np.eye(4)), (True, 0)
    for votes, t in _candidate_transforms(pred, target, ps, gs):
        if votes < len(best) or (votes == len(best) and not best_key[0]):
            break  # votes bound the matches, and a tie cannot beat an identity best
        pairs = _greedy(pred, target, t, ps, gs)
        if not pairs:
            continue
        key = _preference(t, pairs)
        if len(pairs) > len(best) or (len(pairs) == len(best) and key < best_key):
            best, best_key = Matching(pairs, t), key
    return best
