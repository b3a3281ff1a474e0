"""The one learner core: steps train, versions count publications, a restart resumes and never goes down."""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import torch

from common.errors import WireError
from common.policy.config import preset
from common.policy.network import HEADS, InstructioNet
from common.policy.weights import to_model
from common.train import learner
from common.train.checkpoint import CheckpointError
from common.train.config import train_preset
from common.train.learner import (
    PUBLISHED,
    LearnerCore,
    LearnerError,
    adamw,
    autocast,
    fused_adamw,
    resolve_device,
)
from common.wire.messages import SampleBatch

Sampler = Callable[..., SampleBatch]
"""The conftest's `sample` fixture: sample(count, start=0, acted_by=0)."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def make(preset: str, folder: Path | str, **settings: Any) -> LearnerCore:
    """The learner service's core of a preset on the CPU."""
    return LearnerCore(train_preset(preset), folder, preset=preset, **{"device": "cpu", **settings})


def _weights(core: LearnerCore) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in core.model.state_dict().items()}


def test_steps_train_and_versions_count_publications(tmp_path: Path, sample: Sampler) -> None:
    core = make("rc2-cpu", tmp_path, publish_every=2, checkpoint_every=100)
    assert core.should_publish and not core.resumed and core.learner_run_id.startswith("learner-")
    assert core.publish() == 0
    first = core.weights()
    assert (first.policy_version, first.learner_run_id) == (0, core.learner_run_id)
    before = _weights(core)
    figures = core.step(sample(4, acted_by=0))
    assert not core.should_publish  # 1 step of 2
    figures = core.step(sample(4, start=4, acted_by=0))
    after = _weights(core)
    assert any(not torch.equal(before[k], after[k]) for k in before)
    assert (core.train_steps, core.samples) == (2, 8)
    assert {"loss", "grad_norm", "lr"} | {f"loss/{h}" for h in HEADS} <= set(figures)
    assert core.should_publish
    assert core.publish() == 1 and not core.should_publish
    second = core.weights()
    assert second.policy_version == 1
    for name, value in to_model(second).state_dict().items():  # what goes out is the trained model
        torch.testing.assert_close(value, after[name])
    lag = core.step(sample(4, acted_by=0))["policy_lag_versions"]
    assert lag == 1.0  # version 1 published, the batch acted by version 0
    assert json.loads((tmp_path / PUBLISHED).read_text())["policy_version"] == 1


def test_the_loss_balance_of_the_config_is_the_one_trained(tmp_path: Path, sample: Sampler) -> None:
    config = train_preset("rc2-cpu", loss_balance="head")
    core = LearnerCore(config, tmp_path, preset="rc2-cpu", device="cpu")
    figures = core.step(sample(8, acted_by=0))
    heads = sum(figures[f"loss/{h}"] for h in HEADS)  # "head": each head's mean, summed
    assert figures["loss"] == pytest.approx(heads, rel=1e-5)


def test_the_head_weights_of_the_config_are_the_ones_trained(tmp_path: Path, sample: Sampler) -> None:
    weights = {"shape": 3.0, "color": 5.0}
    config = train_preset("rc2-cpu", loss_balance="head", mode_weight=2.0, head_weights=weights)
    core = LearnerCore(config, tmp_path, preset="rc2-cpu", device="cpu")
    figures = core.step(sample(8, acted_by=0))
    factors = {"mode": 2.0, **weights}
    read = [h for h in HEADS if f"loss/{h}" in figures]
    weighted = sum(factors.get(h, 1.0) * figures[f"loss/{h}"] for h in read)
    assert figures["loss"] == pytest.approx(weighted, rel=1e-5)
    assert figures["loss"] > sum(figures[f"loss/{h}"] for h in read)  # the weights did count


def test_a_restart_resumes_and_never_publishes_a_version_again(tmp_path: Path, sample: Sampler) -> None:
    first = make("rc2-cpu", tmp_path, publish_every=1, checkpoint_every=2)
    seen = [first.publish()]
    for step in range(3):
        first.step(sample(2, start=2 * step))
        assert first.should_publish
        seen.append(first.publish())
        if first.should_checkpoint:
            first.save()
            saved = _weights(first)
    assert seen == [0, 1, 2, 3]
    # Killed after publishing version 3 at step 3; the checkpoint is of step 2 (version 2).
    second = make("rc2-cpu", tmp_path, publish_every=1, checkpoint_every=2)
    assert second.resumed and second.learner_run_id != first.learner_run_id
    assert (second.train_steps, second.samples) == (2, 4)
    for name, value in _weights(second).items():
        torch.testing.assert_close(value, saved[name])
    assert second.should_publish
    assert second.publish() == 4  # the restored (step 2) weights are not version 3's
    second.step(sample(2))
    assert second.publish() == 5
    second.save()  # a clean stop
    third = make("rc2-cpu", tmp_path, publish_every=1, checkpoint_every=2)
    assert (third.train_steps, third.policy_version) == (3, 5)
    assert third.publish() == 6  # even after a clean stop: version 5 is taken


def test_another_presets_or_a_foreign_checkpoint_is_refused(tmp_path: Path) -> None:
    make("rc2-cpu", tmp_path / "a").save()
    with pytest.raises(CheckpointError, match="preset 'rc2-cpu', not 'rc4-cpu'.*another --dir"):
        make("rc4-cpu", tmp_path / "a")
    trainers = LearnerCore(train_preset("rc2-cpu"), tmp_path / "b", kind="train", device="cpu")
    trainers.save()  # a one-process Trainer's checkpoint
    with pytest.raises(CheckpointError, match="not a learner checkpoint \\(a train one\\)"):
        make("rc2-cpu", tmp_path / "b")
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / PUBLISHED).write_text("{not json")
    with pytest.raises(CheckpointError, match=PUBLISHED):
        make("rc2-cpu", tmp_path / "c")


def test_a_batch_that_cannot_be_trained_on_is_refused_uncounted(tmp_path: Path, sample: Sampler) -> None:
    core = make("rc2-cpu", tmp_path)
    good = sample(2)
    empty = SampleBatch((), (), 0, 0)
    bad_label = replace(good, transitions=tuple(replace(t, shape=10_000) for t in good.transitions))
    bad_image = replace(good, transitions=(replace(good.transitions[0], image=b"not zstd"),))
    for batch, expected in ((empty, "empty"), (bad_label, "shape"), (bad_image, "zstd")):
        with pytest.raises(WireError, match=expected) as caught:
            core.step(batch)
        assert caught.value.reason == "bad_field"
    assert (core.train_steps, core.samples, core.skipped_rows) == (0, 0, 3)


def test_a_poisoned_row_is_skipped_and_the_rest_trained_on(tmp_path: Path, sample: Sampler) -> None:
    core = make("rc2-cpu", tmp_path)
    good = sample(4)
    rows = list(good.transitions)
    rows[1] = replace(rows[1], mode=99)  # a label outside every head, as a client on the bus may send
    rows[2] = replace(rows[2], image=b"\x28\xb5\x2f\xfd" + bytes(22))  # junk after the zstd magic
    figures = core.step(replace(good, transitions=tuple(rows)))
    assert figures["skipped_rows"] == 2.0 and (core.train_steps, core.samples, core.skipped_rows) == (1, 2, 2)
    assert core.step(good)["skipped_rows"] == 0.0


def test_the_learning_rate_is_cut_by_a_step_or_a_linear_decay(tmp_path: Path) -> None:
    step = LearnerCore(train_preset("rc2-cpu", lr_cut_frames=1000), tmp_path / "step", device="cpu")
    assert [step.lr_at(f) for f in (0, 999, 1000, 10**6)] == [1e-3, 1e-3, 1e-4, 1e-4]
    config = train_preset("rc2-cpu", lr_cut_frames=1000, lr_decay_frames=400, lr_cut_budget_fraction=None)
    decay = LearnerCore(config, tmp_path / "decay", device="cpu")
    assert [decay.lr_at(f) for f in (0, 600, 1000, 10**6)] == pytest.approx([1e-3, 1e-3, 1e-4, 1e-4])
    assert decay.lr_at(800) == pytest.approx(5.5e-4)  # halfway down the ramp
    never = LearnerCore(train_preset("rc2-cpu", lr_cut_frames=None), tmp_path / "never", device="cpu")
    assert never.lr_at(10**9) == 1e-3


def test_a_placed_cut_moves_the_schedule_and_survives_a_restart(tmp_path: Path, sample: Sampler) -> None:
    core = LearnerCore(train_preset("rc2-cpu"), tmp_path, device="cpu")
    core.place_cut(None)  # held: no cut until placed
    assert core.lr_at(10**6) == 1e-3 and not core.cut_placed
    core.place_cut(500)
    assert (core.lr_at(499), core.lr_at(500)) == (1e-3, 1e-4)
    core.step(sample(2))
    core.save()
    restarted = LearnerCore(train_preset("rc2-cpu"), tmp_path, device="cpu")
    assert restarted.cut_placed and restarted.lr_cut_frames == 500
    fresh = LearnerCore(train_preset("rc2-cpu"), tmp_path / "fresh", device="cpu")
    assert not fresh.cut_placed and fresh.lr_cut_frames == 18_432  # the config's


def test_bad_settings_are_named() -> None:
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(LearnerError, match="auto, cpu or cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(LearnerError, match="no CUDA device"):
            resolve_device("cuda")
    with pytest.raises(LearnerError, match="publish_every must be >= 1"):
        make("rc2-cpu", "unused", publish_every=0)


# -- the CUDA branches, chosen with CPU tensors (no GPU in CI) -------------------------------------


def test_adamw_is_fused_on_cuda_only() -> None:
    assert fused_adamw(torch.device("cuda")) and fused_adamw(torch.device("cuda", 0))
    assert not fused_adamw(torch.device("cpu"))
    model = InstructioNet(preset("tiny"))
    config = train_preset("rc2-cpu")
    # torch has fused AdamW kernels for the CPU too, so the CUDA branch's optimiser builds on CPU tensors.
    assert all(group["fused"] is True for group in adamw(model, config, torch.device("cuda")).param_groups)
    for plain in (adamw(model, config, torch.device("cpu")), adamw(model, config)):
        assert all(not group["fused"] for group in plain.param_groups)
        assert [group["weight_decay"] for group in plain.param_groups] == [config.weight_decay, 0.0]


def test_autocast_is_bfloat16_on_cuda_and_off_elsewhere() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # without CUDA torch warns that it disables the context
        on_cuda = autocast(torch.device("cuda"))
    assert isinstance(on_cuda, torch.autocast)
    assert (on_cuda.device, on_cuda.fast_dtype) == ("cuda", torch.bfloat16)
    assert not isinstance(autocast(torch.device("cpu")), torch.autocast)


def test_the_core_takes_its_optimizer_flags_from_its_device(
    tmp_path: Path, sample: Sampler, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert all(not group["fused"] for group in make("rc2-cpu", tmp_path / "cpu").optimizer.param_groups)
    with monkeypatch.context() as patched:
        patched.setattr(learner, "fused_adamw", lambda device: True)  # the CUDA branch, on CPU tensors
        fused = make("rc2-cpu", tmp_path / "run", checkpoint_every=1)
        assert all(group["fused"] is True for group in fused.optimizer.param_groups)
        fused.step(sample(4))
        fused.save()
    # A checkpoint of the fused (CUDA) optimiser resumes unfused where there is no CUDA, and back.
    plain = make("rc2-cpu", tmp_path / "run")
    assert plain.resumed and all(not group["fused"] for group in plain.optimizer.param_groups)
    plain.step(sample(4, start=4))
    plain.save()
    with monkeypatch.context() as patched:
        patched.setattr(learner, "fused_adamw", lambda device: True)
        again = make("rc2-cpu", tmp_path / "run")
        assert again.resumed and all(group["fused"] is True for group in again.optimizer.param_groups)
        again.step(sample(4, start=8))
    assert again.train_steps == 3


@pytest.mark.filterwarnings("ignore:`torch.jit.script_method` is deprecated:DeprecationWarning")
def test_compile_is_wired_without_compiling(tmp_path: Path) -> None:
    core = make("rc2-cpu", tmp_path / "compiled", compile=True)
    # nn.Module.compile wraps the forward in place; torch compiles at the first call, never made here.
    assert core.compiled and core.model._compiled_call_impl is not None
    plain = make("rc2-cpu", tmp_path / "plain")
    assert not plain.compiled and plain.model._compiled_call_impl is None
    assert list(core.model.state_dict()) == list(plain.model.state_dict())  # no `_orig_mod.` prefix
