"""`instructionet data ...` on bad input: each case ends in `error: ...` and status 2, creating nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cli import main
from common.data.registry import generate_scene, generator_for
from common.scene.ldraw import read_scene
from tests.helpers import fails


@pytest.fixture(scope="module")
def stored(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds")
    argv = ["data", "make", "rc-2", "--train", "4", "--test", "3", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    return out / "rc-2.json"


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--seed", "-1"], "argument --seed: must be an integer >= 0, got -1"),
        (["--train", "-2"], "argument --train: must be an integer >= 0, got -2"),
        (["--test", "x"], "argument --test: invalid int value: 'x'"),
        (["--shard-size", "0"], "argument --shard-size: must be an integer >= 1, got 0"),
        (["--workers", "0"], "argument --workers: must be an integer >= 1, got 0"),
        (["--train", "0"], "error: nothing to generate: give --train, --test or --val a count >= 1"),
    ],
)
def test_make_refuses_bad_numbers_and_creates_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], expected: str
) -> None:
    out = tmp_path / "out"
    argv = ["data", "make", "rc-4", "--train", "1", "--out", str(out), "--no-progress"]
    fails([*argv, *extra], capsys, expected)
    assert not out.exists()


def test_make_refuses_bad_names_and_paths(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    fails(["data", "make", "rc-9", "--train", "1", "--out", str(out)], capsys, "unknown dataset 'rc-9'")
    assert not out.exists()
    file = tmp_path / "file.txt"
    file.write_text("x")
    for target in (file, file / "below"):
        fails(["data", "make", "rc-2", "--train", "1", "--out", str(target)], capsys, "not a directory")
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "rc-2").write_text("x")  # where the shard folder should go
    fails(["data", "make", "rc-2", "--train", "1", "--out", str(tmp_path / "d")], capsys, "not a directory")
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["d", "file.txt", "rc-2"]


def test_info_by_path_or_name(stored: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for argv in ([str(stored)], ["--path", str(stored)], ["--path", str(stored.parent)]):
        assert main(["data", "info", *argv]) == 0
        assert json.loads(capsys.readouterr().out)["splits"]["test"] == {"count": 3, "shards": 1}
    assert main(["data", "info", "--dataset", "rc-8", "--seed", "4"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["name"] == "rc-8" and summary["generated"] is True and summary["seed"] == 4
    assert summary["generator"]["bricks"] == 8 and summary["splits"]["test"] == {"count": 1000}
    assert len(summary["class_labels"]) == 6


def test_info_errors_name_both_options(stored: Path, capsys: pytest.CaptureFixture[str]) -> None:
    both = ("--dataset NAME", "--path FILE.json")
    fails(["data", "info"], capsys, "give one dataset", *both)
    fails(["data", "info", str(stored), "--dataset", "rc-2"], capsys, "give one dataset", *both)
    fails(["data", "info", "--dataset", "rc-2", "--path", str(stored)], capsys, "not allowed with")
    fails(["data", "info", "--dataset", "rc-9"], capsys, "unknown dataset 'rc-9'", "--path FILE.json")
    fails(["data", "info", "--dataset", "rc-2", "--verify"], capsys, "--verify checks stored shards")
    fails(["data", "info", "--path", str(stored), "--seed", "1"], capsys, "--seed applies to --dataset")
    fails(["data", "info", "--path", str(stored.parent / "nope.json")], capsys, "not found")


def test_info_refuses_a_truncated_shard(
    stored: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import shutil

    shutil.copytree(stored.parent, tmp_path / "c")
    shard = tmp_path / "c" / "rc-2" / "train-000000.tar"
    shard.write_bytes(shard.read_bytes()[:700])
    fails(["data", "info", str(tmp_path / "c")], capsys, f"{shard}: shard is 700 bytes", "truncated")


def test_export_errors(stored: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "ldraw"
    base = ["data", "export", str(stored), "--out", str(out)]
    fails([*base, "--count", "0"], capsys, "argument --count: must be an integer >= 1, got 0")
    fails([*base, "--start", "-1"], capsys, "argument --start: must be an integer >= 0, got -1")
    fails([*base, "--count", "4"], capsys, "scenes 0..3 of split 'test' of rc-2: it has 3 scenes (0..2)")
    fails([*base, "--split", "dev"], capsys, "no split 'dev'")
    fails([*base, "--format", "obj"], capsys, "invalid choice")
    assert not out.exists()
    file = tmp_path / "file.txt"
    file.write_text("x")
    fails(
        ["data", "export", str(stored), "--count", "1", "--out", str(file)],
        capsys,
        f"--out {file}: exists and is not",
    )
    gen = ["data", "export", "--dataset", "rc-4", "--out", str(out)]
    fails([*gen, "--start", "999", "--count", "2"], capsys, "of rc-4: it has 1000 scenes (0..999)")
    fails([*gen, "--split", "dev"], capsys, "unknown split 'dev'")
    assert not out.exists()


def test_export_a_generated_dataset(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["data", "export", "--dataset", "rc-4", "--seed", "3", "--split", "val", "--start", "5"]
    assert main([*argv, "--count", "2", "--out", str(tmp_path), "--format", "ldr"]) == 0
    paths = [Path(p) for p in capsys.readouterr().out.split()]
    assert [p.name for p in paths] == ["rc-4_val_00000005.ldr", "rc-4_val_00000006.ldr"]
    for index, path in zip((5, 6), paths, strict=True):
        expected = generate_scene(generator_for("rc-4"), 3, "val", index)
        assert read_scene(path).assembly().equals(expected.assembly())


def test_show_errors_before_rendering(
    stored: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    png = str(tmp_path / "grid.png")
    fails(["data", "show", "rc-v", "--count", "0", "--out", png], capsys, "argument --count: must be")
    fails(["data", "show", "rc-v", "--size", "8", "--out", png], capsys, "must be an integer >= 16")
    fails(["data", "show", "rc-v", "--seed", "-1", "--out", png], capsys, "must be an integer >= 0")
    fails(["data", "show", "rc-9", "--out", png], capsys, "unknown dataset 'rc-9'", "--path FILE.json")
    fails(["data", "show", "--out", png], capsys, "give one dataset", "--dataset NAME", "--path FILE.json")
    fails(["data", "show", "rc-v", "--out", str(tmp_path / "grid.jpg")], capsys, "a .png file")
    fails(["data", "show", "rc-v", "--out", str(tmp_path)], capsys, "a .png file")
    fails(["data", "show", "rc-v", "--split", "dev", "--out", png], capsys, "unknown split 'dev'")
    fails(
        ["data", "show", "--path", str(stored), "--count", "5", "--split", "test", "--out", png],
        capsys,
        "has 3",
    )
    assert not list(tmp_path.iterdir())


@pytest.mark.egl
def test_show_a_stored_dataset(stored: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from PIL import Image

    out = tmp_path / "grid.png"
    assert (
        main(
            [
                "data",
                "show",
                "--path",
                str(stored),
                "--split",
                "test",
                "--count",
                "3",
                "--size",
                "32",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert "3 rc-2 test scenes, 64x64 px" in capsys.readouterr().out
    with Image.open(out) as image:
        assert np.asarray(image.convert("RGB")).std() > 5
