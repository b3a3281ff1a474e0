"""bench.learner's GPU figures: named as the contract says, refused cleanly where there is no CUDA."""

from __future__ import annotations

import pytest
import torch

from bench import learner

GPU_FIGURES = (
    "train_samples_per_s_gpu",
    "train_peak_gib_gpu",
    "act_ms_gpu",
    "act_ms_gpu_b1",
    "act_ms_gpu_b32",
)
"""Per preset: `--device cuda`'s figures (e.g. paper_train_samples_per_s_gpu)."""


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the refusal where CUDA is absent")
def test_device_cuda_without_cuda_is_an_error_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        learner.main(["--device", "cuda", "--cores", "0"])
    assert exited.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --device cuda: no CUDA device") and "--device cpu" in err


def test_compile_is_for_the_gpu_figures(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exited:
        learner.main(["--compile", "--cores", "0"])
    assert exited.value.code == 2 and capsys.readouterr().err.startswith("error: --compile")


def test_device_figures_take_the_gpu_branches_on_cpu_tensors() -> None:
    figures: dict[str, float] = {}
    units: dict[str, str] = {}

    def record(key: str, value: float, unit: str, note: str) -> None:
        figures[key], units[key] = value, unit

    learner.device_figures(torch.device("cpu"), record, quick=True, presets=("tiny",), rows=4)
    assert set(figures) == {f"tiny_{name}" for name in GPU_FIGURES} == set(units)
    assert figures["tiny_train_samples_per_s_gpu"] > 0 and figures["tiny_act_ms_gpu_b32"] > 0
    assert figures["tiny_act_ms_gpu"] == figures["tiny_act_ms_gpu_b1"]
    assert figures["tiny_train_peak_gib_gpu"] == 0.0  # CUDA's allocator only
    assert learner.GPU_PRESETS == ("small", "paper")
