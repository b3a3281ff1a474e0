"""The `instructionet` command line, called through main([...]) in-process."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cli import COMMAND_GROUPS, main
from common.scene.ldraw import read_scene


def test_version_and_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("instructionet ")
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "data" in out and "catalog" in out and "demo" in out
    assert main([]) == 2
    assert main(["data"]) == 2
    assert "make" in capsys.readouterr().err
    assert "cli.data" in COMMAND_GROUPS


def test_usage_error_returns_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "make", "rc-4", "--train", "x", "--out", "y"]) == 2
    assert "invalid int value" in capsys.readouterr().err


def test_data_make_info_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ds"
    argv = ["data", "make", "rc-2", "--train", "6", "--test", "3", "--out", str(out), "--seed", "5"]
    assert main([*argv, "--shard-size", "4", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert str(out / "rc-2.json") in printed
    assert "train: 6 scenes in 2 shards" in printed and "test: 3 scenes in 1 shard" in printed
    assert "max instances 2" in printed and "scenes/s" in printed

    assert main(["data", "info", str(out), "--verify"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["name"] == "rc-2" and summary["seed"] == 5 and summary["verified"] is True
    assert summary["splits"] == {"train": {"count": 6, "shards": 2}, "test": {"count": 3, "shards": 1}}

    ldraw = tmp_path / "ldraw"
    assert main(["data", "export", str(out / "rc-2.json"), "--count", "2", "--out", str(ldraw)]) == 0
    paths = [Path(p) for p in capsys.readouterr().out.split()]
    assert [p.name for p in paths] == ["rc-2_test_00000000.mpd", "rc-2_test_00000001.mpd"]
    assert all(len(read_scene(p)) == 2 for p in paths)

    argv = ["data", "export", str(out), "--split", "train", "--start", "4", "--count", "2"]
    assert main([*argv, "--out", str(ldraw), "--format", "ldr"]) == 0
    paths = [Path(p) for p in capsys.readouterr().out.split()]
    assert [p.name for p in paths] == ["rc-2_train_00000004.ldr", "rc-2_train_00000005.ldr"]
    assert paths[0].read_text().startswith("0 rc-2_train_00000004\n")

    assert main(["data", "export", str(out), "--count", "4", "--out", str(ldraw)]) == 2
    assert "it has 3" in capsys.readouterr().err


def test_unknown_dataset_name(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "make", "rc-9", "--train", "1", "--out", str(tmp_path)]) == 2
    captured = capsys.readouterr()
    from common.data.registry import DATASETS

    assert captured.err.strip() == f"error: unknown dataset 'rc-9'; known datasets: {', '.join(DATASETS)}"
    assert "Traceback" not in captured.err


def test_missing_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["data", "info", str(tmp_path / "nope.json")]) == 2
    assert capsys.readouterr().err.startswith("error: ")


def test_catalog(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["catalog"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["id", "name", "ldraw", "description", "studs", "anti", "sym"]
    brick = next(line for line in lines if " brick_2x4 " in line)
    assert brick.split()[:3] == ["20", "brick_2x4", "3001"] and brick.split()[-3:] == ["8", "8", "2"]
    assert any("wing_3x6_right" in line and "54383" in line for line in lines)
    from common.bricks.catalog import all_shapes

    assert lines[-1].startswith(f"{len(all_shapes())} shapes")


def test_demo(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert (out / "rc-4.json").is_file()
    assert "train: 64 scenes" in printed and "test: 16 scenes" in printed
    files = sorted((out / "ldraw").glob("*.ldr"))
    assert [f.name for f in files] == [f"rc-4_test_{i:08d}.ldr" for i in range(4)]
    for f in files:
        assert str(f) in printed
        assert len(read_scene(f)) == 4
    assert "LDU" in printed and ".dat" in printed
