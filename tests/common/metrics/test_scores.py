"""F1b, F1a, F1e and AED: invariances, hand-computed small cases, the paper-mode F1e bug, and the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cli import main
from common.bricks.catalog import shape_by_name
from common.bricks.rotations import rot_y, transform
from common.data.rc import RCConfig, sample_rc_scene
from common.metrics.scores import f1, score
from common.scene.assembly import Assembly
from common.scene.ldraw import write_scene
from common.scene.scene import Scene

RED, BLUE, YELLOW, GREEN = 4, 1, 14, 2


def _lift(y: float, x: float = 0.0) -> np.ndarray:
    return transform(translation=np.array([x, y, 0.0]))


def _target(order: tuple[str, ...] = ("a", "b", "c"), moved: np.ndarray | None = None) -> Scene:
    """Red 2x4 brick, blue 2x4 brick on it, yellow 2x2 plate on that; ids follow `order`."""
    parts = {
        "a": (shape_by_name("brick_2x4"), RED, _lift(0.0)),
        "b": (shape_by_name("brick_2x4"), BLUE, _lift(24.0)),
        "c": (shape_by_name("plate_2x2"), YELLOW, _lift(32.0, -20.0)),
    }
    scene = Scene()
    for key in order:
        shape, color, pose = parts[key]
        scene.add(shape, color, pose if moved is None else moved @ pose)
    return scene


def _with(scene: Scene, shape: str, color: int, pose: np.ndarray) -> Assembly:
    scene = scene.copy()
    scene.add(shape_by_name(shape), color, pose)
    return scene.assembly()


def test_identical_assemblies_score_perfectly() -> None:
    a = _target().assembly()
    assert score(a, a).as_dict() == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0}


def test_empty_against_empty_is_perfect_and_empty_prediction_scores_zero() -> None:
    empty = Assembly.empty()
    assert score(empty, empty).as_dict() == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0}
    s = score(empty, _target().assembly())
    assert (s.f1b, s.f1a, s.f1e, s.aed) == (0.0, 0.0, 0.0, 6.0)  # three inserts at 2 edits each


@pytest.mark.parametrize("seed", range(5))
def test_invariant_under_rigid_transform_and_renumbering(seed: int) -> None:
    rng = np.random.default_rng(seed)
    target = sample_rc_scene(RCConfig(bricks=8), rng)
    moved = transform(rot_y(int(rng.integers(4))), rng.integers(-10, 10, 3) * 20.0)
    renumbered = Scene()
    for inst in reversed(target.instances()):
        renumbered.add(inst.shape, inst.color, moved @ inst.pose)
    s = score(renumbered.assembly(), target.assembly())
    assert s.as_dict() == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0}


def test_one_brick_missing() -> None:
    target = _target().assembly()
    pred = _target(("a", "b")).assembly()
    s = score(pred, target)
    assert s.f1b == pytest.approx(0.8) and s.f1a == pytest.approx(0.8)
    assert s.f1e == pytest.approx(2 / 3)  # found (a, b), missed (b, c)
    assert s.aed == 2.0  # insert + place


def test_one_brick_misplaced_but_still_connected() -> None:
    target = _target().assembly()
    # Centred on brick b instead of at its end: no rigid motion of the whole model explains it.
    pred = _with(_target(("a", "b")), "plate_2x2", YELLOW, _lift(32.0, 0.0))
    s = score(pred, target)
    assert s.f1b == 1.0
    assert s.f1a == pytest.approx(2 / 3)
    assert s.aed == 1.0  # one rigid move
    assert s.f1e == 1.0  # it is connected to the right brick, at other studs


def test_one_extra_brick() -> None:
    target = _target().assembly()
    pred = _with(_target(), "plate_1x2", GREEN, transform(translation=np.array([20.0, 32.0, 10.0])))
    s = score(pred, target)
    assert s.f1b == pytest.approx(6 / 7) and s.f1a == pytest.approx(6 / 7)
    assert s.aed == 1.0  # one removal
    assert s.f1e == pytest.approx(0.8)  # the extra brick's edge is a false positive


def test_one_brick_recoloured() -> None:
    target = _target().assembly()
    pred = _with(_target(("a", "b")), "plate_2x2", GREEN, _lift(32.0, -20.0))
    s = score(pred, target)
    assert s.f1b == pytest.approx(2 / 3) and s.f1a == pytest.approx(2 / 3)
    assert s.aed == 3.0  # remove the green plate (1), insert and place a yellow one (2)
    assert s.f1e == pytest.approx(0.5)


def test_paper_mode_reproduces_the_f1e_pair_order_bug() -> None:
    target = _target().assembly()
    pred = _target(("c", "b", "a")).assembly()  # same model, ids reversed
    assert score(pred, target).f1e == 1.0
    paper = score(pred, target, mode="paper")
    assert paper.f1e < 1.0  # mapped pairs come out as (3, 2) and (2, 1), which never match
    assert (paper.f1b, paper.f1a, paper.aed) == (1.0, 1.0, 0.0)


def test_bad_mode_is_rejected() -> None:
    a = _target().assembly()
    with pytest.raises(ValueError, match="mode"):
        score(a, a, mode="strict")  # type: ignore[arg-type]


def test_f1_edge_cases() -> None:
    assert f1(0, 0, 0) == 1.0
    assert f1(0, 3, 0) == 0.0
    assert f1(1, 1, 1) == pytest.approx(0.5)


def test_score_cli_prints_the_four_metrics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_scene(_target(("a", "b")), tmp_path / "pred.ldr")
    moved = transform(rot_y(1), np.array([100.0, 8.0, -40.0]))
    write_scene(_target(("c", "a", "b"), moved), tmp_path / "target.mpd")
    assert main(["score", str(tmp_path / "pred.ldr"), str(tmp_path / "target.mpd")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"f1b", "f1e", "f1a", "aed"}
    assert out["f1a"] == pytest.approx(0.8) and out["aed"] == 2.0


def test_score_cli_reports_a_bad_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "bad.ldr").write_text("1 4 0 0 0 1 0 0 0 1 0 0 0 1 nosuchpart.dat\n")
    write_scene(_target(), tmp_path / "target.ldr")
    assert main(["score", str(tmp_path / "bad.ldr"), str(tmp_path / "target.ldr")]) == 2
    err = capsys.readouterr().err
    assert "bad.ldr:1" in err and "nosuchpart" in err
