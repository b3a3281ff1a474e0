"""The one-process trainer: epochs log and checkpoint, resumed runs continue exactly, checkpoints are safe."""

from __future__ import annotations

import json
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch

from common.train import checkpoint, loop
from common.train.config import TrainConfig, TrainConfigError, train_preset
from common.train.loop import Trainer
from common.train.model import load_policy
from common.wire.labels import Mode
from tests.fakes import FakeRenderer

pytestmark = pytest.mark.slow


def _config(**overrides: object) -> TrainConfig:
    small = {
        "envs": 2,
        "steps_per_epoch": 16,
        "samples_per_epoch": 32,
        "batch_size": 8,
        "replay_size": 500,
        "heldout_states": 16,
    }
    return train_preset("rc2-cpu", **{**small, **overrides})  # type: ignore[arg-type]


def _weights(trainer: Trainer) -> dict[str, torch.Tensor]:
    return {k: v.clone() for k, v in trainer.model.state_dict().items()}


def test_epochs_log_checkpoint_and_plot(tmp_path: Path) -> None:
    trainer = Trainer(_config(), tmp_path, renderer=FakeRenderer)
    trainer.run(frames=32, progress=False)
    trainer.close()
    records = [json.loads(line) for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert [r["epochs"] for r in records] == [1, 2] and records[-1]["frames"] == 32
    assert records[-1]["samples"] == 64 and records[-1]["policy_version"] == 2
    assert {
        "loss/mode",
        "loss/click",
        "accuracy/mode",
        "train_samples_per_s",
        "env_steps_per_s",
        "heldout/accuracy/mode",
        "heldout/accuracy/color",
    } <= set(records[-1])
    assert (tmp_path / "curve.png").stat().st_size > 1000
    model, config, version = load_policy(tmp_path)
    assert version == 2 and config == _config()
    for name, value in model.state_dict().items():
        torch.testing.assert_close(value, trainer.model.state_dict()[name])


def test_a_resumed_run_continues_exactly(tmp_path: Path) -> None:
    straight = Trainer(_config(), tmp_path / "a", renderer=FakeRenderer)
    straight.run(frames=48, progress=False)
    first = Trainer(_config(), tmp_path / "b", renderer=FakeRenderer)
    first.run(frames=16, progress=False)
    first.close()
    resumed = Trainer(_config(), tmp_path / "b", renderer=FakeRenderer)  # picks up the checkpoint
    assert resumed.counters["frames"] == 16 and resumed.policy.version == 1
    resumed.run(frames=48, progress=False)
    assert resumed.counters == straight.counters
    a, b = _weights(straight), _weights(resumed)
    for name in a:
        assert torch.equal(a[name], b[name]), name
    log = lambda p: [json.loads(x)["loss"] for x in (p / "log.jsonl").read_text().splitlines()]  # noqa: E731
    assert log(tmp_path / "a") == log(tmp_path / "b")
    straight.close()
    resumed.close()


def test_resuming_with_another_config_is_refused(tmp_path: Path) -> None:
    trainer = Trainer(_config(), tmp_path, renderer=FakeRenderer)
    trainer.run(frames=16, progress=False)
    trainer.close()
    with pytest.raises(checkpoint.CheckpointError, match="another training config"):
        Trainer(_config(alpha=1.0), tmp_path, renderer=FakeRenderer)


def test_checkpoints_refuse_pickled_code_corruption_and_mismatched_state(tmp_path: Path) -> None:
    trainer = Trainer(_config(), tmp_path / "run", renderer=FakeRenderer)
    trainer.save()
    trainer.close()
    run = tmp_path / "run"
    assert checkpoint.load(run).state is not None
    (run / checkpoint.STATE).write_bytes(b"\x93\x01")  # truncated msgpack
    with pytest.raises(checkpoint.CheckpointError, match="corrupt|not the state"):
        checkpoint.load(run)
    evil = tmp_path / "evil"
    evil.mkdir()
    torch.save({"format": 1, "fn": print}, evil / checkpoint.WEIGHTS)  # a pickled callable
    with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
        checkpoint.load(evil)
    (evil / checkpoint.WEIGHTS).write_bytes(b"not a zip")
    with pytest.raises(checkpoint.CheckpointError, match="not a readable checkpoint"):
        checkpoint.load(evil)
    with pytest.raises(checkpoint.CheckpointError, match="no checkpoint"):
        checkpoint.load(tmp_path / "nowhere")


def test_bad_training_configs_are_named() -> None:
    with pytest.raises(TrainConfigError, match="unknown training preset"):
        train_preset("rc3")
    with pytest.raises(TrainConfigError, match="unknown training config field"):
        train_preset("rc2-cpu", alfa=1.0)
    with pytest.raises(TrainConfigError, match="alpha"):
        train_preset("rc2-cpu", alpha=1.5)
    with pytest.raises(TrainConfigError, match="steps_per_epoch"):
        train_preset("rc2-cpu", steps_per_epoch=0)


def test_paper_presets_carry_the_papers_table() -> None:
    rows = {name: train_preset(name) for name in ("rc2", "rc4", "rc8", "rcv")}
    assert [c.total_frames for c in rows.values()] == [2_600_000, 7_900_000, 19_700_000, 19_700_000]
    assert [c.steps_per_epoch for c in rows.values()] == [8192, 8192, 8192, 32768]
    assert [c.replay_size for c in rows.values()] == [32768, 32768, 32768, 131072]
    assert all(c.alpha == 0.75 and c.policy == "paper" and c.samples_per_insert == 2.0 for c in rows.values())
    assert rows["rc8"].lr_cut_frames == 15_800_000 and rows["rc2"].lr_cut_frames is None
    assert train_preset("rc2-bc").alpha == 1.0
    assert train_preset("rc2-cut").policy_overrides == {"conditional": False}


def _as_format_1(run: Path) -> None:
    """Rewrite a Trainer's checkpoint in the schema the Trainer wrote before there was one checkpoint."""
    import msgpack

    new = torch.load(run / checkpoint.WEIGHTS, weights_only=True)
    state = msgpack.unpackb((run / checkpoint.STATE).read_bytes(), raw=False, strict_map_key=False)
    counters = dict(new["counters"])
    version = counters.pop("policy_version")
    old = {
        "format": 1,
        "state_token": new["state_token"],
        "train_config": new["train_config"],
        "policy_config": new["policy_config"],
        "model": new["model"],
        "optimizer": new["optimizer"],
        "counters": counters,
        "learner_steps": counters["train_steps"],
        "policy_version": version,
        "torch_rng": new["rng"],
    }
    torch.save(old, run / checkpoint.WEIGHTS)
    flat = {"format": 1, "token": state["token"], **state["state"]}
    (run / checkpoint.STATE).write_bytes(msgpack.packb(flat, use_bin_type=True))


def test_a_checkpoint_of_the_old_trainer_schema_loads_and_resumes(tmp_path: Path) -> None:
    straight = Trainer(_config(), tmp_path / "a", renderer=FakeRenderer)
    straight.run(frames=32, progress=False)
    straight.close()
    first = Trainer(_config(), tmp_path / "b", renderer=FakeRenderer)
    first.run(frames=16, progress=False)
    first.close()
    _as_format_1(tmp_path / "b")
    assert torch.load(tmp_path / "b" / checkpoint.WEIGHTS, weights_only=True)["format"] == 1
    model, config, version = load_policy(tmp_path / "b")
    assert (version, config) == (1, _config())
    resumed = Trainer(_config(), tmp_path / "b", renderer=FakeRenderer)
    assert resumed.counters["frames"] == 16 and resumed.policy.version == 1
    resumed.run(frames=32, progress=False)
    resumed.close()
    assert resumed.counters == straight.counters and resumed.policy.version == straight.policy.version == 2
    for name, value in straight.model.state_dict().items():
        assert torch.equal(value, resumed.model.state_dict()[name]), name


def test_a_checkpoint_whose_counters_are_not_counts_is_refused_by_name(tmp_path: Path) -> None:
    trainer = Trainer(_config(heldout_states=0), tmp_path, renderer=FakeRenderer)
    trainer.save()
    trainer.close()
    saved = torch.load(tmp_path / checkpoint.WEIGHTS, weights_only=True)
    for bad in ("500", True, -1, 2.5):
        torch.save(
            {**saved, "counters": {**saved["counters"], "lr_cut_placed": bad}}, tmp_path / checkpoint.WEIGHTS
        )
        with pytest.raises(checkpoint.CheckpointError, match="counters must be integers >= 0"):
            checkpoint.load(tmp_path)


def test_a_checkpoint_of_an_unknown_schema_is_refused_by_name(tmp_path: Path) -> None:
    torch.save({"format": 2, "state_token": "x", "model": {}}, tmp_path / checkpoint.WEIGHTS)
    with pytest.raises(checkpoint.CheckpointError, match=r"format 2 schema \{kind, preset, train_config"):
        load_policy(tmp_path)
    torch.save({"format": 7}, tmp_path / checkpoint.WEIGHTS)
    with pytest.raises(checkpoint.CheckpointError, match="format 1 or 2 .*found 7"):
        load_policy(tmp_path)
    torch.save({"format": 1, "model": {}, "kind": "mystery"}, tmp_path / checkpoint.WEIGHTS)
    with pytest.raises(checkpoint.CheckpointError, match="format 1 \\(Trainer or learner\\) schema"):
        load_policy(tmp_path)


def test_the_papers_protocol_settings_reach_the_run(tmp_path: Path) -> None:
    config = _config(alpha=0.0, expert_warmup_frames=16, truncate_unchanged=6)
    assert config.train_env == {"max_steps_unchanged": 6} and config.env == {}
    trainer = Trainer(config, tmp_path, renderer=FakeRenderer)
    assert all(env.config.max_steps_unchanged == 6 for env in trainer.envs)  # training envs only
    trainer.collect(8)
    assert trainer.behaviour.alpha == 1.0  # warming up: the expert acts whatever alpha says
    trainer.collect(8)
    trainer.collect(8)
    assert trainer.behaviour.alpha == 0.0 and trainer.counters["frames"] >= 24
    trainer.close()
    paper = train_preset("rc2")
    assert (paper.expert_warmup_frames, paper.truncate_unchanged, paper.cursor_dropout) == (32768, 6, 0.5)
    assert paper.eval_sample and train_preset("rc2-bce").cursor_dropout == 0.0


def test_loss_weights_name_the_heads_that_differ_from_one() -> None:
    assert train_preset("rc2-cpu").loss_weights == {}
    config = train_preset("rc2-cpu", mode_weight=4.0, head_weights={"release": 3, "click": 1.0})
    assert config.loss_weights == {"mode": 4.0, "release": 3.0}


def test_replay_mode_weights_reach_the_trainers_replay(tmp_path: Path) -> None:
    assert train_preset("rc2").replay_weights == {}  # the paper's uniform replay
    assert train_preset("rc2-cpu").replay_weights == {Mode.INSERT: 2.0, Mode.ASSEMBLE: 3.0, Mode.ROTATE: 2.0}
    config = train_preset(
        "rc2-cpu",
        envs=2,
        steps_per_epoch=8,
        samples_per_epoch=8,
        batch_size=4,
        heldout_states=0,
        replay_mode_weights={"insert": 3, "assemble": 2.0},
    )
    assert config.replay_weights == {Mode.INSERT: 3.0, Mode.ASSEMBLE: 2.0}
    trainer = Trainer(config, tmp_path, renderer=FakeRenderer)
    assert trainer.replay.mode_weights == {Mode.INSERT: 3.0, Mode.ASSEMBLE: 2.0}
    trainer.run(frames=8, progress=False)
    trainer.close()
    resumed = Trainer(config, tmp_path, renderer=FakeRenderer)  # a resumed replay keeps its weights
    assert resumed.replay.mode_weights == {Mode.INSERT: 3.0, Mode.ASSEMBLE: 2.0} and len(resumed.replay)
    resumed.close()


def test_a_budget_places_the_lr_cut_in_time_and_a_resumed_run_keeps_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    clock = [0.0]  # each epoch takes a minute of this clock
    fake = SimpleNamespace(monotonic=lambda: clock[0], perf_counter=time.perf_counter)
    monkeypatch.setattr(loop, "time", fake)
    config = _config(lr_cut_frames=24, lr_cut_budget_fraction=0.5, heldout_states=0)
    trainer = Trainer(config, tmp_path, renderer=FakeRenderer)
    epoch = trainer.epoch

    def timed_epoch() -> dict[str, object]:
        record = epoch()
        clock[0] += 60
        return record

    monkeypatch.setattr(trainer, "epoch", timed_epoch)
    trainer.run(minutes=3, progress=False)  # epochs start at 0, 1 and 2 minutes; the cut at 1.5
    trainer.close()
    lrs = [json.loads(line)["lr"] for line in (tmp_path / "log.jsonl").read_text().splitlines()]
    assert lrs == pytest.approx([1e-3, 1e-3, 1e-4])  # the second epoch, at 32 frames, is past 24: held
    assert trainer.core.cut_placed and trainer.core.lr_cut_frames == 32
    resumed = Trainer(config, tmp_path, renderer=FakeRenderer)
    assert resumed.core.cut_placed and resumed.core.lr_at(31) == 1e-3 and resumed.core.lr_at(32) == 1e-4
    resumed.close()
    unbudgeted = Trainer(config, tmp_path / "frames", renderer=FakeRenderer)
    unbudgeted.run(frames=32, progress=False)  # no budget: the cut stays at the config's frames
    unbudgeted.close()
    lrs = [json.loads(line)["lr"] for line in (tmp_path / "frames" / "log.jsonl").read_text().splitlines()]
    assert lrs == pytest.approx([1e-3, 1e-4]) and not unbudgeted.core.cut_placed


def test_protocol_settings_out_of_range_are_named() -> None:
    for field, value, message in (
        ("expert_warmup_frames", -1, "expert_warmup_frames must be >= 0"),
        ("truncate_unchanged", 0, "truncate_unchanged must be >= 1"),
        ("cursor_dropout", 1.0, r"cursor_dropout must be in \[0, 1\)"),
        ("loss_balance", "batch", "loss_balance must be one of"),
        ("mode_weight", 0.0, "mode_weight must be > 0"),
        ("head_weights", {"mode": 2.0}, "the mode's is mode_weight"),
        ("head_weights", {"colour": 2.0}, "head_weights must map heads of"),
        ("head_weights", [2.0], "head_weights must map heads of"),
        ("head_weights", {"release": 0}, "head_weights must be finite numbers > 0"),
        ("head_weights", {"release": "3"}, "head_weights must be finite numbers > 0"),
        ("head_weights", {"release": True}, "head_weights must be finite numbers > 0"),
        ("head_weights", {"release": float("inf")}, "head_weights must be finite numbers > 0"),
        ("replay_mode_weights", {"INSERT": 2.0}, "replay_mode_weights must map modes of"),
        ("replay_mode_weights", [2.0], "replay_mode_weights must map modes of"),
        ("replay_mode_weights", {"insert": 0}, "replay_mode_weights must be finite numbers > 0"),
        ("replay_mode_weights", {"insert": float("nan")}, "replay_mode_weights must be finite numbers > 0"),
        ("lr_decay_frames", -1, "lr_decay_frames must be >= 0"),
        ("lr_cut_budget_fraction", 0.0, r"lr_cut_budget_fraction must be in \(0, 1\] or None"),
        ("lr_cut_budget_fraction", 1.5, r"lr_cut_budget_fraction must be in \(0, 1\] or None"),
        ("lr_cut_budget_fraction", "0.5", r"lr_cut_budget_fraction must be in \(0, 1\] or None"),
        ("lr_cut_budget_fraction", True, r"lr_cut_budget_fraction must be in \(0, 1\] or None"),
        ("lr_decay_frames", 100, "set lr_cut_budget_fraction=null to ramp"),
    ):
        with pytest.raises(TrainConfigError, match=message):
            train_preset("rc2-cpu", **{field: value})
    with pytest.raises(TrainConfigError, match=r"must not exceed lr_cut_frames \(18432\)"):
        train_preset("rc2-cpu", lr_decay_frames=20_000, lr_cut_budget_fraction=None)
    with pytest.raises(TrainConfigError, match="lr_decay_frames needs lr_cut_frames"):
        train_preset("rc2", lr_decay_frames=100)
    with pytest.raises(TrainConfigError, match="summed-probability cursor loss, not 'bce'"):
        train_preset("rc2-cpu", cursor_dropout=0.5, policy_overrides={"cursor_loss": "bce"})
