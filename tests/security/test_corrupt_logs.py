"""i. Corrupt episode logs: one flipped byte anywhere in an MCAP file is an `error:` with exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.security.attacker import flipped, mcap_places
from tests.security.harness import ROOT

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One expert episode of rc-2, as `log_episodes` (and so the evaluator's writer) writes it."""
    from common.rollout.policy import ExpertPolicy
    from common.telemetry.mcap_writer import log_episodes
    from tests.fakes import FakeRenderer

    path = tmp_path_factory.mktemp("mcap") / "episode.mcap"
    return log_episodes(path, ExpertPolicy(), dataset="rc-2", episodes=1, renderer=FakeRenderer())


def test_a_flipped_byte_in_the_header_the_data_or_the_summary_is_an_error(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli import main

    data = log.read_bytes()
    places = mcap_places(data)
    assert places["header"] < places["data"] < places["summary"] < len(data)
    for place, offset in places.items():
        (tmp_path / f"{place}.mcap").write_bytes(flipped(data, offset))
    # The command itself, as a process (one of them: each start imports for seconds on this box).
    done = subprocess.run(
        [sys.executable, "-m", "cli", "episode", "replay", str(tmp_path / "header.mcap")],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert done.returncode == 2 and done.stderr.startswith("error: "), done
    assert "Traceback" not in done.stderr and str(tmp_path / "header.mcap") in done.stderr, done.stderr
    assert main(["episode", "show", str(log)]) == 0  # the file is sound: only a flip makes it an error
    capsys.readouterr()
    for place in places:
        path = tmp_path / f"{place}.mcap"
        assert main(["episode", "replay", str(path)]) == 2, place
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "Traceback" not in err and str(path) in err, (place, err)


def test_a_flipped_byte_at_any_of_many_offsets_is_an_error(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cli import main

    data = log.read_bytes()
    path = tmp_path / "flipped.mcap"
    undetected = []
    for offset in sorted({*range(0, len(data), max(1, len(data) // 48)), len(data) - 1}):
        path.write_bytes(flipped(data, offset))
        status = main(["episode", "replay", str(path)])
        err = capsys.readouterr().err
        if status != 2 or not err.startswith("error: ") or "Traceback" in err:
            undetected.append((offset, status, err[-300:]))
    assert not undetected, undetected
