"""`instructionet episode show` and `replay`: summaries, strips, reproduced and tampered logs, bad input."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from cli import main
from common.env.break_and_make import BreakAndMakeEnv
from common.rollout.episode import run_episode
from common.rollout.policy import ExpertPolicy, Mixture, RandomPolicy
from common.telemetry.mcap_writer import EpisodeLogWriter, log_episodes
from common.telemetry.strip import strip_size
from tests.fakes import FakeRenderer


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three episodes of a 0.75 expert / random mixture on rc-2."""
    space = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2").action_space
    path = tmp_path_factory.mktemp("cli") / "run.mcap"
    policy = Mixture(0.75, RandomPolicy(space))
    return log_episodes(path, policy, dataset="rc-2", episodes=3, seed0=4, renderer=FakeRenderer())


@pytest.fixture(scope="module")
def tampered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two expert episodes, the second's first click moved off its brick before it was logged."""
    env = BreakAndMakeEnv(renderer=FakeRenderer(), dataset="rc-2", split="test")
    path = tmp_path_factory.mktemp("cli") / "tampered.mcap"
    with EpisodeLogWriter(path, {"run_id": "tampered"}) as writer:
        for i in range(2):
            steps = list(run_episode(env, ExpertPolicy(), seed=i, index=i))
            if i == 1:
                moved = {**steps[0].action, "click": np.array([0, 0])}
                steps[0] = dataclasses.replace(steps[0], action=moved)
            writer.write_episode(steps, episode_index=i, seed=i, scene_index=i, dataset="rc-2")
    return path


@pytest.mark.egl
def test_replay_reproduces_every_episode(log: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["episode", "replay", str(log)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out[:3]] == ["episode 0", "episode 1", "episode 2"]
    assert all("reproduced" in line for line in out[:3])
    assert out[-1] == f"{log}: 3 of 3 episodes reproduced"


@pytest.mark.egl
def test_replay_detects_a_tampered_action(tampered: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["episode", "replay", str(tampered)]) == 1
    out = capsys.readouterr().out.splitlines()
    assert "reproduced" in out[0]
    assert out[1] == "episode 1: DIFFERS: step 0: code 'no_snap', recorded 'ok'"
    assert out[-1] == f"{tampered}: 1 of 2 episodes reproduced"


def test_show_prints_the_summary_and_writes_the_strip(
    log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out_png = tmp_path / "strip.png"
    assert main(["episode", "show", str(log), "--episode", "1", "--out", str(out_png)]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"{log}: 3 episodes, ") and '"run_id": ' in out and '"scene_ids": [0, 1, 2]' in out
    assert "episode 2: seed 6, rc-2 test scene 2, " in out and "mean of 3: f1b " in out
    assert "  step 0: " in out and f"{out_png}: episode 1, " in out
    from common.telemetry.mcap_reader import EpisodeLogReader

    frames = EpisodeLogReader(log).entry(1).frames
    with Image.open(out_png) as image:
        assert image.format == "PNG" and image.size == strip_size(min(frames, 16), 128)


def test_show_without_out_only_prints(log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["episode", "show", str(log)]) == 0
    out = capsys.readouterr().out
    assert "mean of 3" in out and "step 0" not in out


@pytest.mark.parametrize("command", ["show", "replay"])
@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda d, log: d / "missing.mcap", "no such file"),
        (lambda d, log: _write(d / "notes.mcap", b"not a log\n"), "not an MCAP file"),
        (lambda d, log: _write(d / "cut.mcap", log.read_bytes()[:-100]), "truncated"),
    ],
)
def test_bad_files_are_errors(
    command: str, make, expected: str, log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = make(tmp_path, log)
    assert main(["episode", command, str(path)]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("error: ") and expected in err, err


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--episode", "3"], "holds no episode 3 (episodes: 0, 1, 2)"),
        (["--episode", "-1"], "argument --episode: must be an integer >= 0"),
        (["--out", "strip.jpg"], "argument --out: must be a .png file"),
        (["--frames", "0"], "argument --frames: must be an integer in 1..64"),
    ],
)
def test_bad_show_options_are_errors(
    extra: list[str], expected: str, log: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    monkeypatch.chdir(tmp_path)
    assert main(["episode", "show", str(log), *extra]) == 2
    captured = capsys.readouterr()
    assert "error: " in captured.err and expected in captured.err, captured.err
    assert captured.out == "" and list(tmp_path.iterdir()) == []


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path
