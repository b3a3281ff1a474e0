"""Mode names: weights by lower-case name become weights by `Mode` value, and a wrong name is named."""

from __future__ import annotations

import pytest

from common.wire.labels import Mode, by_mode


def test_names_become_mode_values() -> None:
    assert by_mode({"insert": 2, "assemble": 3.5}) == {Mode.INSERT: 2.0, Mode.ASSEMBLE: 3.5}
    assert by_mode({}) == {}


@pytest.mark.parametrize("name", ["colour", "INSERT", ""])
def test_a_name_that_is_not_a_modes_is_refused(name: str) -> None:
    with pytest.raises(ValueError, match=r"not modes: .*; modes: rotate, translate, insert"):
        by_mode({name: 1.0})


def test_a_name_that_is_not_a_string_is_refused_not_crashed_on() -> None:
    # A checkpoint's stored config is read back through this: its keys are not ours to trust.
    with pytest.raises(ValueError, match="not modes: \\['2'\\]"):
        by_mode({2: 1.0})  # type: ignore[dict-item]
