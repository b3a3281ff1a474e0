"""`instructionet env show`: a picture sheet from a named or a stored dataset; bad input ends in `error:`."""

from __future__ import annotations

from pathlib import Path

import pytest
from PIL import Image

from cli import main
from tests.helpers import fails


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--size", "0"], "argument --size: must be an integer in 16..2048, got 0"),
        (["--size", "5000"], "argument --size: must be an integer in 16..2048, got 5000"),
        (["--seed", "-3"], "argument --seed: must be an integer >= 0, got -3"),
        (["--index", "-1"], "argument --index: must be an integer >= 0, got -1"),
        (["--index", "1000"], "index 1000 out of range: split 'test' of rc-4 has 1000 scenes (0..999)"),
        (["--out", "noext"], "argument --out: must be a .png file, got 'noext'"),
        (["--dataset", "rc-99"], "unknown dataset 'rc-99'"),
        (["--dataset", "rc-2", "--path", "x.json"], "not allowed with argument"),
        (["--path", "missing.json"], "missing.json"),
        (["--path", "missing.json", "--dataset-seed", "2"], "--dataset-seed applies to --dataset NAME only"),
    ],
)
def test_bad_input_is_a_clear_error(
    extra: list[str], expected: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = ["--out", str(tmp_path / "sheet.png")] if "--out" not in extra else []
    fails(["env", "show", *out, *extra], capsys, expected)
    assert not (tmp_path / "sheet.png").exists()


@pytest.mark.egl
def test_show_a_stored_dataset_by_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["data", "make", "rc-2", "--test", "2", "--out", str(tmp_path / "ds"), "--no-progress"]
    assert main(argv) == 0
    sheet = tmp_path / "sheet.png"
    argv = ["env", "show", "--path", str(tmp_path / "ds" / "rc-2.json"), "--index", "1", "--out", str(sheet)]
    assert main(argv) == 0
    assert "rc-2/test scene 1" in capsys.readouterr().out
    assert Image.open(sheet).size[0] > 4 * 300
