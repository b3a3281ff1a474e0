"""`instructionet keys`: private keys made 0600 and kept, trusted.json rewritten, bad names refused."""

from __future__ import annotations

import json
import stat
from pathlib import Path

import pytest

from cli import main


def test_keys_are_made_once_and_trusted_json_names_them_all(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "keys"
    assert main(["keys", str(folder), "learner", "actor0"]) == 0
    first = (folder / "learner.key").read_text()
    assert main(["keys", str(folder), "learner", "actor-box2"]) == 0
    out = capsys.readouterr().out
    assert "kept key learner" in out and "new key actor-box2" in out
    assert (folder / "learner.key").read_text() == first
    assert stat.S_IMODE(folder.stat().st_mode) == 0o700
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o600 for p in folder.glob("*.key"))
    assert sorted(json.loads((folder / "trusted.json").read_text())) == ["actor-box2", "actor0", "learner"]


def test_a_bad_name_is_an_error_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["keys", str(tmp_path / "keys"), "Learner!"]) == 2
    assert "error: key name 'Learner!'" in capsys.readouterr().err
