"""`instructionet train` and `eval`: bad input is `error: ...` with status 2; eval prints the table."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import pytest

from cli import main
from common.train.config import train_preset
from common.train.learner import LearnerCore
from common.train.loop import Trainer
from common.wire.messages import SampleBatch
from tests.fakes import FakeRenderer
from tests.helpers import fails


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["train", "--preset", "rc3", "--out", "RUN"], "unknown training preset 'rc3'"),
        (["train", "--out", "RUN", "--minutes", "0"], "argument --minutes: must be > 0 minutes"),
        (["train", "--out", "RUN", "--frames", "-5"], "argument --frames: must be an integer >= 1"),
        (["train", "--out", "RUN", "--device", "tpu"], "argument --device: invalid choice"),
        (["eval", "--checkpoint", "nowhere"], "no checkpoint there"),
        (["eval", "--checkpoint", "RUN", "--episodes", "0"], "argument --episodes: must be an integer >= 1"),
        (["eval", "--checkpoint", "RUN", "--probe", "0"], "argument --probe: must be an integer >= 1"),
    ],
)
def test_bad_input_is_a_clear_error(
    argv: list[str],
    expected: str,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    fails(argv, capsys, expected)
    assert not (tmp_path / "RUN").exists()


@pytest.mark.egl
def test_eval_prints_the_table_and_writes_the_csv(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = train_preset(
        "rc2-cpu", envs=1, steps_per_epoch=8, samples_per_epoch=8, batch_size=8, env={"max_steps": 30}
    )
    trainer = Trainer(config, tmp_path / "run", renderer=FakeRenderer)
    trainer.run(frames=8, progress=False)
    trainer.close()
    log = tmp_path / "eval.mcap"
    assert main(["eval", "--checkpoint", str(tmp_path / "run"), "--episodes", "2", "--mcap", str(log)]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["dataset"] == "rc-2" and row["episodes"] == 2 and row["policy_version"] == 1
    assert {"f1b", "f1e", "f1a", "aed"} <= set(row) and Path(row["csv"]).is_file()
    assert row["mcap"] == str(log)
    assert main(["episode", "replay", str(log)]) == 0  # the logged episodes reproduce their scores


@pytest.mark.egl
def test_eval_takes_a_learner_services_folder_as_it_takes_a_train_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], sample: Callable[..., SampleBatch]
) -> None:
    folder = tmp_path / "learner"
    core = LearnerCore(train_preset("rc2-cpu"), folder, preset="rc2-cpu", device="cpu")
    core.publish()  # what the service does: version 0 at the start, then every K steps, saved on stop
    for start in (0, 4):
        core.step(sample(4, start=start))
    core.publish()
    core.save()
    assert main(["eval", "--checkpoint", str(folder), "--episodes", "1", "--probe", "24"]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["dataset"] == "rc-2" and row["episodes"] == 1 and row["policy_version"] == 1
    assert Path(row["csv"]).parent == folder
    mode = row["heldout"]["mode"]  # the probe: every held state reads the mode
    assert mode["rows"] == 24 and mode["ci95_low"] <= mode["accuracy"] <= mode["ci95_high"]
    assert {"mode", "shape", "color"} <= set(row["heldout"])
