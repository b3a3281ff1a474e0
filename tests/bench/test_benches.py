"""Every benchmark runs with --quick and ends with one JSON line carrying its contract figure names."""

from __future__ import annotations

import importlib
import importlib.util
import json
import runpy
import sys
from pathlib import Path
from unittest import mock

import pytest

CONTRACTS = {
    "collision": {"static_checks_per_s", "motion_checks_per_s", "connect_update_ms"},
    "generate": {"rc8_scenes_per_s"},
    "render": {"obs_ms_40", "naive_obs_ms_40"},
    "env_step": {"rc8_valid_steps_per_s", "rc8_random_steps_per_s"},
    "expert": {"rc8_label_ms", "rcv_label_ms"},
    "metrics": {"rcv_metrics_ms"},
    "learner": {"tiny_train_samples_per_s", "paper_train_samples_per_s_cpu", "tiny_act_ms", "paper_act_ms"},
    "replay": {"inserts_per_s", "sample64_p50_ms", "bytes_per_transition_rc8", "bytes_per_transition_rcv"},
    "bus": {
        "bus_overhead_fraction",
        "bus_overhead_fraction_1",
        "bus_overhead_fraction_2",
        "transitions_per_s_zenoh_1",
        "transitions_per_s_zenoh_2",
        "transitions_per_s_inprocess_1",
        "transitions_per_s_inprocess_2",
        "mb_per_s_zenoh_1",
        "mb_per_s_zenoh_2",
    },
    "pipeline": {
        "env_steps_per_s_1",
        "env_steps_per_s_2",
        "learner_samples_per_s",
        "signing_actor_cpu_fraction",
    },
    "learning": {
        "rc2_cpu_60min_f1a",
        "rc2_cpu_60min_f1b",
        "rc2_cpu_60min_heldout_color",
        "rc2_cpu_60min_heldout_mode",
        "rc2_cpu_60min_final_heldout_states",
        "rc2_cpu_60min_final_heldout_color",
        "rc2_cpu_60min_final_heldout_color_ci95_low",
        "rc2_cpu_60min_final_heldout_color_ci95_high",
    },
    "codec": {
        "batch_bytes",
        "batch_encode_mb_per_s",
        "batch_decode_mb_per_s",
        "batch_to_pairs_transitions_per_s",
        "weights_encode_mb_per_s",
        "weights_decode_mb_per_s",
        "sign_ms_per_batch",
        "verify_ms_per_batch",
        "sign_ms_per_weights",
        "verify_ms_per_weights",
    },
    "expert_solve": {
        "rc2_success",
        "rc4_success",
        "rc8_success",
        "rcv_success",
        "rc4_random25_success",
        "rc8_random25_success",
    },
}

OPTIONAL = {"replay": ("torchrl", {"inserts_vs_torchrl_memmap", "sample64_vs_torchrl"})}
"""Figures a bench gives only where an optional package (the `bench` extra) is installed."""


def expected(name: str) -> set[str]:
    """The contract figure names of a bench, with its optional ones where their package is importable."""
    package, figures = OPTIONAL.get(name, ("", set()))
    return CONTRACTS[name] | (figures if package and importlib.util.find_spec(package) else set())


@pytest.mark.egl
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CONTRACTS))
def test_quick_run_prints_the_contract_figures(
    name: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    module = importlib.import_module(f"bench.{name}")
    module.main(
        ["--quick", "--cores", "0", *(["--out", str(tmp_path / "run")] if name == "learning" else [])]
    )
    last = capsys.readouterr().out.strip().splitlines()[-1]
    line = json.loads(last)
    assert line["bench"] == name
    assert expected(name) <= set(line["figures"])
    assert set(line["figures"]) == set(line["units"])
    assert all(isinstance(v, (int, float)) for v in line["figures"].values())


@pytest.mark.parametrize("name", sorted(CONTRACTS))
def test_each_bench_runs_as_a_module(
    name: str, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    # `python -m bench.NAME` is how users run them; --help parses and exits before any work. A module
    # imported already (by the quick runs) would be run over its old self, which runpy warns about.
    monkeypatch.delitem(sys.modules, f"bench.{name}", raising=False)
    with pytest.raises(SystemExit) as exited, mock.patch.object(sys, "argv", [name, "--help"]):
        runpy.run_module(f"bench.{name}", run_name="__main__")
    assert exited.value.code == 0 and "--quick" in capsys.readouterr().out
