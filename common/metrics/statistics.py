"""Match statistics: true positives, misplaced (connected / disconnected), false positives and negatives."""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from common.metrics.matching import Matching, match_assemblies
from common.scene.assembly import Assembly


@dataclass(frozen=True)
class MatchStatistics:
    """How a predicted assembly differs from a target under one matching.

    Attributes:
        matching: the alignment used.
        connected: misplaced bricks (right shape and colour, wrong pose) that have at least one
            connection identical to the target's (same snaps, to a matched neighbour): pred -> target.
        disconnected: the other misplaced bricks: pred -> target.
        false_positives: predicted ids with no target of the same shape and colour left.
        false_negatives: target ids with no prediction of the same shape and colour left.
    """

    matching: Matching
    connected: dict[int, int]
    disconnected: dict[int, int]
    false_positives: list[int]
    false_negatives: list[int]

    @property
    def true_positives(self) -> dict[int, int]:
        """Correctly placed bricks: pred -> target."""
        return self.matching.pairs

    @property
    def error(self) -> int:
        """LTRON's reward error: misplaced-connected + 2 misplaced-disconnected + FP + 3 FN."""
        return (
            len(self.connected)
            + 2 * len(self.disconnected)
            + len(self.false_positives)
            + 3 * len(self.false_negatives)
        )

    @property
    def perfect(self) -> bool:
        """Nothing misplaced, missing or extra."""
        return self.error == 0


def _edge_set(edges: np.ndarray) -> set[tuple[int, int, int, int]]:
    live = edges[:, edges[0] > 0]
    return {(a, b, sa, sb) for a, b, sa, sb in live.T.tolist()}


MEMO_SIZE = 256
"""Matchings `match_statistics` remembers. An actor asks for the same one many times: the env's reward
and the expert's label of one state, and every state a failed action left as it was (69% of the calls
of an actor tick measured, a third of its expert time)."""
_MEMO: OrderedDict[tuple[object, ...], MatchStatistics] = OrderedDict()
_MEMO_LOCK = threading.Lock()


def _content(assembly: Assembly) -> tuple[object, ...]:
    return tuple(
        (array.dtype.str, array.shape, array.tobytes())
        for array in (assembly.shape, assembly.color, assembly.pose, assembly.edges)
    )


def match_statistics(
    pred: Assembly, target: Assembly, transform: np.ndarray | None = None
) -> MatchStatistics:
    """Match pred to target (at a given transform, or the best one) and classify every brick.

    The best matching of two assemblies is remembered by their content (`MEMO_SIZE` of them, the
    least recently used dropped first): the result is shared, and must not be modified.
    """
    if transform is not None:
        return _statistics(pred, target, transform)
    key = (_content(pred), _content(target))
    with _MEMO_LOCK:
        found = _MEMO.get(key)
        if found is not None:
            _MEMO.move_to_end(key)
            return found
    found = _statistics(pred, target, None)
    with _MEMO_LOCK:
        _MEMO[key] = found
        if len(_MEMO) > MEMO_SIZE:
            _MEMO.popitem(last=False)
    return found


def _statistics(pred: Assembly, target: Assembly, transform: np.ndarray | None) -> MatchStatistics:
    matching = match_assemblies(pred, target, transform)
    tp = matching.pairs
    matched_g = set(tp.values())
    spare_p = [int(p) for p in pred.instance_ids if int(p) not in tp]
    spare_g = [int(g) for g in target.instance_ids if int(g) not in matched_g]
    misplaced: dict[int, int] = {}
    taken: set[int] = set()
    for p in spare_p:  # pair leftovers of the same shape and colour, lowest ids first
        for g in spare_g:
            if g not in taken and pred.shape[p] == target.shape[g] and pred.color[p] == target.color[g]:
                misplaced[p] = g
                taken.add(g)
                break
    target_edges = _edge_set(target.edges)
    connected: dict[int, int] = {}
    for a, b, sa, sb in _edge_set(pred.edges):
        if a in misplaced and b in tp and (misplaced[a], tp[b], sa, sb) in target_edges:
            connected[a] = misplaced[a]
    disconnected = {p: g for p, g in misplaced.items() if p not in connected}
    return MatchStatistics(
        matching=matching,
        connected=connected,
        disconnected=disconnected,
        false_positives=[p for p in spare_p if p not in misplaced],
        false_negatives=[g for g in spare_g if g not in taken],
    )
