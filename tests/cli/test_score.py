"""`instructionet score`: metrics as JSON, every bad input an `error: ...` with exit 2, large models."""

from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from cli import main
from common.scene import ldraw
from common.scene.ldraw import format_ldraw

IDENTITY = "1 0 0 0 1 0 0 0 1"
GOOD = f"1 4 0 0 0 {IDENTITY} 3001.dat\n1 1 0 -24 0 {IDENTITY} 3001.dat\n"


def _run(capsys: pytest.CaptureFixture[str], *args: str | Path) -> tuple[int, str, str]:
    status = main(["score", *map(str, args)])
    out, err = capsys.readouterr()
    return status, out, err


@pytest.fixture
def good(tmp_path: Path) -> Path:
    path = tmp_path / "good.ldr"
    path.write_text(GOOD)
    return path


def test_scores_a_pair_of_files(capsys: pytest.CaptureFixture[str], good: Path) -> None:
    status, out, _ = _run(capsys, good, good, "--mode", "paper")
    assert status == 0 and json.loads(out) == {"f1b": 1.0, "f1e": 1.0, "f1a": 1.0, "aed": 0.0}


def _bad_input(tmp_path: Path, kind: str) -> Path:
    path = tmp_path / f"{kind}.ldr"
    if kind == "directory":
        path.mkdir()
    elif kind == "empty":
        path.write_text("")
    elif kind == "comments":
        path.write_text("0 just a title\n")
    elif kind == "unknown_part":
        path.write_text(f"1 4 0 0 0 {IDENTITY} nosuchpart.dat\n")
    elif kind == "too_many_parts":
        path.write_text(f"1 4 0 0 0 {IDENTITY} 3001.dat\n" * (ldraw.MAX_PARTS + 1))
    elif kind == "too_big":
        path.write_text(GOOD + "0 padding\n" * (ldraw.MAX_FILE_BYTES // 10 + 1))
    return path


@pytest.mark.parametrize(
    ("kind", "message"),
    [
        ("missing", "no such file"),
        ("directory", "is a directory"),
        ("empty", "contains no parts"),
        ("comments", "contains no parts"),
        ("unknown_part", ":1: unknown part 'nosuchpart.dat'"),
        ("too_many_parts", f":{ldraw.MAX_PARTS + 1}: the model has more than {ldraw.MAX_PARTS} parts"),
        ("too_big", f"larger than the limit of {ldraw.MAX_FILE_BYTES} bytes"),
    ],
)
@pytest.mark.parametrize("side", ["prediction", "target"])
def test_bad_input_is_an_error_with_exit_2(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, good: Path, kind: str, message: str, side: str
) -> None:
    bad = _bad_input(tmp_path, kind)
    status, out, err = _run(capsys, *((bad, good) if side == "prediction" else (good, bad)))
    assert status == 2 and out == ""
    assert err.startswith(f"error: {bad}") and message in err, err


def test_bad_mode_is_a_usage_error(capsys: pytest.CaptureFixture[str], good: Path) -> None:
    status, _, err = _run(capsys, good, good, "--mode", "strict")
    assert status == 2 and "error: argument --mode: invalid choice: 'strict'" in err


def test_help_states_the_limits() -> None:
    from cli import build_parser

    text = " ".join(build_parser()._subparsers._group_actions[0].choices["score"].format_help().split())  # type: ignore[union-attr]
    assert f"{ldraw.MAX_PARTS:,} parts" in text and f"{ldraw.MAX_FILE_BYTES // 2**20} MiB" in text


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (bytes(range(256)) * 4, "not a text file"),
        (b"\x89PNG\r\n\x1a\n\xff\xfe\x1b[31m\x07 garbage", ":1: unknown line type '\\ufffdPNG'"),
        (b"1 4 0 0 0 1 0 0 0 1 0 0 0 1 \x1b[2J\x07\xff.dat\n", ":1: unknown part '\\x1b[2j\\x07\\ufffd.dat'"),
    ],
)
def test_binary_files_are_described_not_echoed(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, good: Path, content: bytes, message: str
) -> None:
    bad = tmp_path / "image.ldr"
    bad.write_bytes(content)
    status, _, err = _run(capsys, bad, good)
    assert status == 2 and str(bad) in err and message in err, err
    assert all(" " <= c <= "~" for c in err.rstrip("\n")), "raw bytes reached the terminal"
    assert len(err) < 300


def test_huge_coordinates_are_refused_without_numpy_warnings(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, good: Path
) -> None:
    bad = tmp_path / "far.ldr"
    bad.write_text(f"1 4 1e308 0 -1e308 {IDENTITY} 3001.dat\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        status, _, err = _run(capsys, bad, good)
    assert (
        status == 2
        and f"far.ldr:1: field x = '1e308' is beyond the {ldraw.MAX_COORDINATE:g} LDU limit" in err
    )


def _grid(count: int, moved: np.ndarray, keep: np.ndarray) -> str:
    """Stacks of two connected bricks on a lattice, ten colours by five shapes."""
    parts = []
    for i in range(count):
        stack, level = divmod(i, 2)
        x, z = 100.0 * (stack % 50), 100.0 * (stack // 50)
        pose = np.eye(4)
        pose[:3, 3] = (x, 24.0 * level, z)
        if keep[i]:
            part = ("3001", "3003", "3004", "3010", "3009")[stack % 5]
            parts.append((part, (1, 2, 4, 5, 7, 14, 15, 19, 25, 28)[(stack // 5) % 10], moved @ pose))
    return format_ldraw(parts, kind="ldr")


def test_a_large_model_scores_in_seconds(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    count = 5000
    rng = np.random.default_rng(0)
    moved = np.eye(4)
    moved[:3, 3] = (40.0, 8.0, -20.0)
    (tmp_path / "target.ldr").write_text(_grid(count, np.eye(4), np.ones(count, bool)))
    (tmp_path / "pred.ldr").write_text(_grid(count, moved, rng.random(count) > 0.1))
    start = time.perf_counter()
    status, out, _ = _run(capsys, tmp_path / "pred.ldr", tmp_path / "target.ldr")
    seconds = time.perf_counter() - start
    assert status == 0
    scores = json.loads(out)
    assert scores["f1b"] == scores["f1a"] and 0.9 < scores["f1a"] < 1.0
    assert seconds < 20.0  # a few seconds on one core; loose for a loaded CI machine


def test_too_many_same_kind_bricks_to_match_is_an_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    # 1,500 identical 1x1 bricks (four symmetries each): 9 million candidate transforms.
    lines = [f"1 4 {40 * (i % 40)} 0 {40 * (i // 40)} {IDENTITY} 3005.dat" for i in range(1500)]
    path = tmp_path / "wall.ldr"
    path.write_text("\n".join(lines) + "\n")
    status, out, err = _run(capsys, path, path)
    assert status == 2 and out == ""
    assert err.startswith("error: matching needs 9000000 candidate transforms") and "limit of" in err
