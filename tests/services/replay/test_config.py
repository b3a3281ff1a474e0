"""`instructionet replay --mode-weights`: what parses, and the error that names what does not."""

from __future__ import annotations

import pytest

from cli import build_parser
from services.replay.config import ReplayConfig


def _parsed(*flags: str) -> ReplayConfig:
    return ReplayConfig.from_args(
        build_parser().parse_args(["replay", "--connect", "tcp/127.0.0.1:1", "--dir", "r", *flags])
    )


def test_mode_weights_parse_by_name() -> None:
    assert _parsed().mode_weights == {}
    assert _parsed("--mode-weights", "insert=2, ASSEMBLE=3.5,").mode_weights == {
        "insert": 2.0,
        "assemble": 3.5,
    }


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("insert", "is not MODE=WEIGHT"),
        ("colour=2", "is not MODE=WEIGHT with a mode of rotate, translate"),
        ("insert=0", "the weight of insert must be a finite number > 0"),
        ("insert=inf", "finite number > 0"),
        ("insert=two", "finite number > 0, got 'two'"),
    ],
)
def test_bad_mode_weights_are_an_error_naming_the_part(
    text: str, named: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exited:
        _parsed("--mode-weights", text)
    assert exited.value.code == 2 and named in capsys.readouterr().err
