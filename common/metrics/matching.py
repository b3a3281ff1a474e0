"""Assembly matching: the single rigid transform that aligns the most bricks, found by hashed voting."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from common.bricks.catalog import shape_by_id
from common.metrics import paper
from common.metrics.voting import candidates
from common.scene.assembly import Assembly

Mode = Literal["fixed", "paper"]
""""fixed": the corrected rules (default); "paper": LTRON's rules, to compare with published numbers."""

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
_PoseTest = Callable[[int, np.ndarray, np.ndarray], bool]


@dataclass(frozen=True)
class _Rules:
    """What differs between the modes: the pose test, the vote rotations, raw-pose proposals only."""

    pose_test: _PoseTest
    vote_rotations: Callable[[int], np.ndarray]
    ltron_search: bool
    """Propose from raw poses only and settle ties by LTRON's search order, as LTRON does."""


_RULES: dict[str, _Rules] = {
    "fixed": _Rules(poses_match, _symmetries, ltron_search=False),
    # Votes over every rotation LTRON's pose test accepts keep the bound on matches valid.
    "paper": _Rules(paper.poses_match, paper.accepted_rotations, ltron_search=True),
}


def _ltron_shape_order(pred: Assembly, exclude_pred: set[int] | frozenset[int]) -> dict[int, int]:
    """Shape -> place in LTRON's search, which visits the prediction's rarest shapes first.

    The same numpy sort, so equally common shapes come in the same order too.
    """
    shapes = pred.shape.copy()
    shapes[list(exclude_pred)] = 0
    unique, counts = np.unique(shapes, return_counts=True)
    return {int(s): i for i, s in enumerate(unique[np.argsort(counts)].tolist())}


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
    pred: Assembly,
    target: Assembly,
    t: np.ndarray,
    ps: np.ndarray,
    index: dict[_Key, list[int]],
    pose_test: _PoseTest = poses_match,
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
                    (g for g in bucket if g not in used and pose_test(shape, moved[k], target.pose[g])),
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


def _preference(t: np.ndarray, pairs: dict[int, int]) -> tuple[bool, int, float, float]:
    """Tie-break key between transforms that match equally many bricks (smaller wins).

    The identity first; then the transform that keeps the oldest (lowest-id) predicted brick in
    place, so a newly added brick never moves the frame the rest of the assembly is judged in; then
    the one closest to the identity, in rotation angle and then in translation, so a symmetric
    model is not judged turned half around when it also matches as placed.
    """
    rotation_gap = round(3.0 - float(np.trace(t[:3, :3])), 6)  # 0 for no rotation, 4 for a half turn
    return (
        bool(np.abs(t - _IDENTITY).max() > 1e-6),
        min(pairs),
        rotation_gap,
        round(float(np.linalg.norm(t[:3, 3])), 6),
    )


def match_assemblies(
    pred: Assembly,
    target: Assembly,
    transform: np.ndarray | None = None,
    exclude_pred: set[int] | frozenset[int] = frozenset(),
    exclude_target: set[int] | frozenset[int] = frozenset(),
    tie_break: bool = True,
    mode: Mode = "fixed",
) -> Matching:
    """The rigid transform aligning the most (shape, colour, pose) pairs, and its one-to-one pairs.

    Args:
        transform: evaluate only this transform (e.g. the identity, as the expert does).
        exclude_pred, exclude_target: instance ids to leave out (used by the edit distance).
        tie_break: resolve ties between equally good transforms (see `_preference`) rather than
            keeping the first found; the edit distance's later rounds skip it for speed.
        mode: "paper" uses LTRON's pose test (`common.metrics.paper`), proposes transforms from
            raw poses only and, among transforms matching equally many bricks, takes the one
            LTRON's search meets first, as LTRON does.

    Candidates come from voting (`common.metrics.voting`): every same-kind pair and symmetry
    proposes T = pose_target @ S @ inverse(pose_pred); candidates are verified by greedy matching
    against a position hash, most-voted first, until the votes left cannot beat the best. This
    replaces LTRON's O(N^2) loop that rebuilt a KD-tree per candidate.

    Raises:
        MatchingTooLarge: too many same-kind pairs to vote with (see `voting.MAX_PROPOSALS`).
    """
    rules = _RULES[mode]
    ps = np.array([i for i in pred.instance_ids.tolist() if i not in exclude_pred], dtype=np.int64)
    gs = np.array([i for i in target.instance_ids.tolist() if i not in exclude_target], dtype=np.int64)
    if len(ps) == 0 or len(gs) == 0:
        return Matching({}, np.eye(4) if transform is None else transform)
    index = _target_index(target, gs)
    if transform is not None:
        return Matching(_greedy(pred, target, transform, ps, index, rules.pose_test), transform)
    order = _ltron_shape_order(pred, exclude_pred) if rules.ltron_search else None
    best, best_key = Matching({}, np.eye(4)), (True, 0, 0.0, 0.0)
    for candidate in candidates(pred, target, ps, gs, rules.vote_rotations, order):
        if candidate.votes < len(best) or (
            candidate.votes == len(best) and not rules.ltron_search and (not tie_break or not best_key[0])
        ):
            break  # votes bound the matches; a tie cannot beat an identity best (or is not wanted)
        pairs = _greedy(pred, target, candidate.transform, ps, index, rules.pose_test)
        if not pairs:
            continue
        key = (
            (False, candidate.order, 0.0, 0.0)
            if rules.ltron_search
            else _preference(candidate.transform, pairs)
        )
        if len(pairs) > len(best) or (len(pairs) == len(best) and key < best_key):
            best, best_key = Matching(pairs, candidate.transform), key
    return best
