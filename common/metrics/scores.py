"""F1b, F1a, F1e and assembly edit distance (AED), as LTRON's evaluation defines them."""

from __future__ import annotations

from collections import Counter
from dataclasses import asdict, dataclass

from common.metrics.matching import Mode, match_assemblies
from common.scene.assembly import Assembly

__all__ = ["Mode", "Scores", "edit_distance", "f1", "f1_assembly", "f1_bricks", "f1_edges", "score"]


@dataclass(frozen=True)
class Scores:
    """The four metrics of the paper (section 4.1)."""

    f1b: float
    f1e: float
    f1a: float
    aed: float

    def as_dict(self) -> dict[str, float]:
        """{"f1b", "f1e", "f1a", "aed"}."""
        return asdict(self)


def f1(tp: int, fp: int, fn: int, mode: Mode = "fixed") -> float:
    """F1 from counts: 0 when p + r = 0; 1.0 when there is nothing to find and nothing found.

    In "paper" mode that last case is 0, as in LTRON, whose precision and recall are 0 then (so a
    one-brick target, which has no edges, scores F1e 0 there).
    """
    if tp + fp + fn == 0:
        return 1.0 if mode == "fixed" else 0.0
    p = tp / (tp + fp) if tp + fp else 0.0
    r = tp / (tp + fn) if tp + fn else 0.0
    return 2 * p * r / (p + r) if p + r else 0.0


def f1_bricks(pred: Assembly, target: Assembly, mode: Mode = "fixed") -> float:
    """F1b: F1 over the multisets of (shape, colour), ignoring pose."""

    def bag(a: Assembly) -> Counter[tuple[int, int]]:
        ids = a.instance_ids
        return Counter(zip(a.shape[ids].tolist(), a.color[ids].tolist(), strict=True))

    p, g = bag(pred), bag(target)
    tp = sum((p & g).values())
    return f1(tp, sum(p.values()) - tp, sum(g.values()) - tp, mode)


def f1_assembly(pred: Assembly, target: Assembly, matched: int | None = None, mode: Mode = "fixed") -> float:
    """F1a: F1 of the bricks matched under the single best rigid transform.

    Args:
        matched: the size of that matching when already known (the edit distance computes it first).
    """
    tp = len(match_assemblies(pred, target, mode=mode)) if matched is None else matched
    return f1(tp, len(pred) - tp, len(target) - tp, mode)


def edit_distance(pred: Assembly, target: Assembly, mode: Mode = "fixed") -> tuple[int, dict[int, int], int]:
    """AED, the correspondence it builds (pred id -> target id), and the size of its first matching.

    The first alignment is free; every further rigid group that must be moved costs one edit; each
    remaining extra brick costs 1 (remove) and each missing brick 2 (insert and place). The first
    matching is F1a's, so its size is returned for reuse.
    """
    used_p: set[int] = set()
    used_g: set[int] = set()
    correspondence: dict[int, int] = {}
    edits = -1  # the first, global alignment is free
    first = -1
    while True:
        m = match_assemblies(
            pred, target, exclude_pred=used_p, exclude_target=used_g, tie_break=first < 0, mode=mode
        )
        first = len(m) if first < 0 else first
        if not m.pairs:
            break
        edits += 1
        correspondence.update(m.pairs)
        used_p |= m.pairs.keys()
        used_g |= set(m.pairs.values())
    edits = max(edits, 0)
    extra = len(pred) - len(used_p)
    missing = len(target) - len(used_g)
    return edits + extra + 2 * missing, correspondence, first


def f1_edges(pred: Assembly, target: Assembly, correspondence: dict[int, int], mode: Mode = "fixed") -> float:
    """F1e: F1 over brick-to-brick connections (snap ids ignored) mapped through a correspondence.

    In "paper" mode a mapped pair keeps its order, reproducing LTRON's bug that counts a correct
    edge whose ids swap order as both a false positive and a false negative; "fixed" sorts it.
    """

    def pairs(edges: Assembly) -> set[tuple[int, int]]:
        live = edges.edges[:, edges.edges[0] > 0]
        return {(a, b) for a, b in zip(live[0].tolist(), live[1].tolist(), strict=True) if 0 < a <= b}

    mapped = set()
    for a, b in pairs(pred):
        ma, mb = correspondence.get(a, -1), correspondence.get(b, -1)
        mapped.add((min(ma, mb), max(ma, mb)) if mode == "fixed" else (ma, mb))
    truth = pairs(target)
    tp = len(mapped & truth)
    return f1(tp, len(mapped) - tp, len(truth) - tp, mode)


def score(pred: Assembly, target: Assembly, mode: Mode = "fixed") -> Scores:
    """All four metrics of a predicted assembly against its target.

    Raises:
        ValueError: an unknown mode.
        MatchingTooLarge: too many same-kind brick pairs to match (see `voting.MAX_PROPOSALS`).
    """
    if mode not in ("fixed", "paper"):
        raise ValueError(f"mode must be 'fixed' or 'paper', got {mode!r}")
    aed, correspondence, first = edit_distance(pred, target, mode)
    return Scores(
        f1b=f1_bricks(pred, target, mode),
        f1e=f1_edges(pred, target, correspondence, mode),
        f1a=f1_assembly(pred, target, matched=first, mode=mode),
        aed=float(aed),
    )
