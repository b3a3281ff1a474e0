"""The GPU machine's scripts, checked without running them: syntax, time limits, the wheels they carry."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import tomllib
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[2]
CHECK = ROOT / "scripts" / "device_check.sh"
WHEELS = ROOT / "scripts" / "device_wheels.sh"
BUDGET_S = 540
"""The whole check must end within 9 minutes (one device call may run 10)."""

IMAGE_HAS = {"torch", "numpy", "scipy", "pillow", "matplotlib", "msgpack", "prometheus-client", "tqdm"}
"""The project's runtime dependencies that the GPU machine's image holds (stack-notes section 10)."""


def normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def functions(text: str) -> dict[str, str]:
    """Shell function name -> body, for functions written `name() {` ... `}` (or on one line)."""
    found = dict(re.findall(r"^(\w+)\(\) \{ (.*) \}$", text, re.M))
    found |= dict(re.findall(r"^(\w+)\(\) \{[ \t]*(?:#[^\n]*)?\n(.*?)^\}", text, re.M | re.S))
    return found


@pytest.mark.parametrize("script", [CHECK, WHEELS], ids=lambda p: p.name)
def test_the_scripts_parse(script: Path) -> None:
    result = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert script.stat().st_mode & 0o111, f"{script.name} is not executable"


def test_each_step_runs_under_its_time_limit_and_the_default_steps_fit_the_budget() -> None:
    text = CHECK.read_text()
    block = re.search(r"declare -A LIMITS=\((.*?)\)", text, re.S)
    assert block, "no LIMITS table"
    limits = {name: int(seconds) for name, seconds in re.findall(r"\[(\w+)\]=(\d+)", block.group(1))}
    default = re.search(r"^DEFAULT_STEPS=\(([^)]*)\)", text, re.M)
    assert default, "no DEFAULT_STEPS"
    steps = default.group(1).split()
    assert {"setup", "learner", "render", "pipeline", "up"} <= set(steps)
    assert all(step in limits for step in steps), f"a default step without a limit: {steps} vs {limits}"
    assert sum(limits[step] for step in steps) <= BUDGET_S, limits
    bodies = functions(text)
    assert "timeout" in bodies["limited"] and "STEP_END" in bodies["limited"]
    assert set(limits) == {name.removeprefix("step_") for name in bodies if name.startswith("step_")}
    for name in limits:
        body = bodies[f"step_{name}"]
        # Every program a step starts runs through `limited`, i.e. under timeout, within the step's limit.
        starts = re.compile(r'"\$PYTHON"|\bdpkg\b|\bldconfig\b')
        commands = [line for line in body.splitlines() if starts.search(line)]
        assert commands, f"step {name} starts nothing"
        for line in commands:
            assert "limited " in line, f"step {name} runs without a time limit: {line.strip()}"
    # The main loop sets each step's deadline from its limit before running it.
    assert re.search(r"STEP_END=\$\(\(\$\(date \+%s\) \+ LIMITS\[\$name\]\)\)", text)


def test_the_steps_run_the_contracts() -> None:
    bodies = functions(CHECK.read_text())
    assert "-m bench.learner --device cuda" in bodies["step_learner"]
    assert "--compile" in bodies["step_compile"]
    assert "-m bench.render" in bodies["step_render"]
    assert "-m bench.pipeline --quick --learner cuda --actors 1,2,4,8,14" in bodies["step_pipeline"]
    assert "--preset rc2 --device cuda" in bodies["step_up"] and "scripts/device_up.py" in bodies["step_up"]
    setup = bodies["step_setup"]
    assert "--no-index --no-deps --no-compile --no-cache-dir --upgrade" in setup
    assert "--target /tmp/site .whl/*.whl" in setup
    assert "/usr/local/nvidia" in setup  # the debs go into / only on the machine with the driver


def test_the_wheels_are_every_runtime_dependency_the_image_lacks() -> None:
    text = WHEELS.read_text()
    needed = re.search(r"^NEEDED=\((.*?)\)", text, re.M | re.S)
    assert needed
    carried = {normal(name) for name in needed.group(1).split()}
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    runtime = {normal(re.split(r"[=<>~! ]", requirement)[0]) for requirement in project}
    assert runtime - IMAGE_HAS <= carried, runtime - IMAGE_HAS - carried
    assert not carried & {normal(name) for name in IMAGE_HAS}  # two numpys would stop the install
    assert "--no-deps" in text and "--python-version 3.12" in text and "64 * 1024 * 1024" in text
    ignored = (ROOT / ".gitignore").read_text().splitlines()
    assert "/.whl/" in ignored and "/.gl/" in ignored


def load_device_up() -> ModuleType:
    spec = importlib.util.spec_from_file_location("device_up", ROOT / "scripts" / "device_up.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_device_up_reports_rates_over_the_training_window(tmp_path: Path) -> None:
    device_up = load_device_up()

    def scrape(samples: float, inserts: float, lag: float, actor: bool = True) -> dict:
        learner = {
            "inet_learner_samples_total": [({}, samples)],
            "inet_learner_policy_lag_versions": [({}, lag)],
            "inet_learner_blocked_seconds_total": [({}, samples / 1000)],
            "inet_learner_train_steps_total": [({}, samples / 64)],
            "inet_learner_policy_version": [({}, samples / 3200)],
        }
        replay = {"inet_replay_inserts_total": [({}, inserts)]}
        actors = {"actor0": {"inet_actor_env_steps_total": [({}, inserts)]}} if actor else {"actor0": {}}
        return {"learner": learner, "replay": replay, **actors}

    scrapes = [
        (0.0, scrape(0, 500, 0)),  # not trained yet: outside the window
        (5.0, scrape(640, 1000, 1)),
        (10.0, scrape(3840, 2600, 2)),
        (15.0, scrape(7040, 4200, 4)),
        (20.0, scrape(7040, 4200, 4, actor=False)),  # the actors stopped: outside the window
    ]
    log = tmp_path / "log.jsonl"
    log.write_text(
        '{"samples": 3200, "frames": 2000, "wall_seconds": 10.0}\n'
        "not json\n"
        '{"samples": 9600, "frames": 5200, "wall_seconds": 20.0}\n'
    )
    figures = device_up.figures_of(scrapes, log)
    assert figures["learner_samples_per_s"] == pytest.approx(640.0)
    assert figures["env_steps_per_s"] == pytest.approx(320.0) == figures["actor_env_steps_per_s"]
    assert figures["window_s"] == 10.0 and figures["learner_blocked_fraction"] == pytest.approx(0.64)
    assert (figures["policy_lag_versions_median"], figures["policy_lag_versions_max"]) == (2, 4)
    assert figures["train_steps"] == 110 and figures["policy_version"] == 2.2
    assert figures["log_samples_per_s"] == 640.0 and figures["log_env_steps_per_s"] == 320.0
    assert set(figures) <= set(device_up.UNITS)
    assert device_up.figures_of([], tmp_path / "absent.jsonl") == {}
