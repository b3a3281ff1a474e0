"""`instructionet policy info`: one JSON line per preset; an unknown preset is an error, exit 2."""

from __future__ import annotations

import json

import pytest

from cli import main


def test_info_prints_the_papers_sizes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["policy", "info", "--preset", "paper"]) == 0
    line = json.loads(capsys.readouterr().out.strip())
    assert {k: line[k] for k in ("preset", "blocks", "width", "heads", "tokens")} == {
        "preset": "paper",
        "blocks": 12,
        "width": 512,
        "heads": 8,
        "tokens": 130,
    }
    assert 40e6 < line["params"] < 70e6
    assert line["taps"] == [3, 6, 9, 12]


def test_an_unknown_preset_is_an_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["policy", "info", "--preset", "huge"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: unknown policy preset 'huge'")


def test_the_group_alone_prints_its_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["policy"]) == 2
    assert "info" in capsys.readouterr().err
