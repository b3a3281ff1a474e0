"""What `instructionet up` starts: a config per service that its command line parses back to, ports."""

from __future__ import annotations

import io
import math
import socket
from pathlib import Path

import pytest

from cli import build_parser
from common.errors import InstructioNetError
from common.train.config import TrainConfigError, train_preset
from common.wire.signing import make_keys
from services.actor.config import ActorConfig
from services.config import to_argv
from services.launcher.main import Launcher
from services.launcher.plan import UpConfig, plan
from services.replay.config import ReplayConfig
from tests.helpers import fails


def test_every_service_gets_a_command_line_the_real_parser_accepts(tmp_path: Path) -> None:
    processes = plan(UpConfig(out=tmp_path, actors=3, router_port=7000, metrics_base=8000, alpha=0.5, envs=2))
    assert [p.name for p in processes] == [
        "router",
        "replay",
        "learner",
        "evaluator",
        "actor0",
        "actor1",
        "actor2",
    ]
    parser = build_parser()
    make_keys(tmp_path / "keys", [p.name for p in processes[1:]])  # what the launcher does first
    for process in processes:
        args = parser.parse_args(to_argv(process.config))
        assert args.command == process.role == process.name.rstrip("0123456789")
        assert type(process.config).from_args(args) == process.config  # the command line says it all
        assert process.log == tmp_path / "logs" / f"{process.name}.log"
        if process.name != "router":
            assert args.connect == ["tcp/127.0.0.1:7000"] and args.run == "up"
            assert args.metrics_port == process.metrics_port
            # Each process signs with its own key and trusts the run's keys.
            assert args.signing_key == tmp_path / "keys" / f"{process.name}.key"
            assert args.trusted_keys == tmp_path / "keys" / "trusted.json"
    assert [p.metrics_port for p in processes] == [0, 8000, 8001, 8002, 8003, 8004, 8005]
    actors = [parser.parse_args(to_argv(p.config)) for p in processes[4:]]
    assert (
        [a.seed for a in actors] == [0, 1, 2] and {a.alpha for a in actors} == {0.5} and actors[0].envs == 2
    )
    replay = parser.parse_args(to_argv(processes[1].config))
    assert replay.samples_per_insert == train_preset("rc2-cpu").samples_per_insert
    assert replay.dir == tmp_path / "replay" and replay.capacity == train_preset("rc2-cpu").replay_size


def test_without_learning_only_the_router_the_replay_and_the_actors_start(tmp_path: Path) -> None:
    processes = plan(UpConfig(out=tmp_path, actors=2, learn=False))
    assert [p.name for p in processes] == ["router", "replay", "actor0", "actor1"]


def test_a_zero_rate_turns_the_limiter_off_and_extra_fields_reach_their_service(tmp_path: Path) -> None:
    processes = plan(UpConfig(out=tmp_path, samples_per_insert=0, extra={"actor": {"mixture": "episode"}}))
    parser = build_parser()
    assert parser.parse_args(to_argv(processes[1].config)).samples_per_insert is None
    assert parser.parse_args(to_argv(processes[-1].config)).mixture == "episode"


def test_the_presets_replay_mode_weights_reach_the_replay(tmp_path: Path) -> None:
    weights = train_preset("rc2-cpu").replay_mode_weights
    assert weights  # the CPU presets sample by mode
    (replay,) = [p.config for p in plan(UpConfig(out=tmp_path)) if p.name == "replay"]
    assert isinstance(replay, ReplayConfig) and replay.mode_weights == weights
    assert build_parser().parse_args(to_argv(replay)).mode_weights == weights
    (paper,) = [p.config for p in plan(UpConfig(out=tmp_path, preset="rc2")) if p.name == "replay"]
    assert isinstance(paper, ReplayConfig) and paper.mode_weights == {}


def test_the_replay_tolerance_covers_the_actors_batches(tmp_path: Path) -> None:
    ratio = train_preset("rc2-cpu").samples_per_insert
    (replay,) = [p.config for p in plan(UpConfig(out=tmp_path)) if p.name == "replay"]
    assert isinstance(replay, ReplayConfig)
    assert replay.tolerance == math.ceil(
        4 * max(ratio * ActorConfig.batch_size, train_preset("rc2-cpu").batch_size)
    )
    bigger = plan(UpConfig(out=tmp_path, extra={"actor": {"batch_size": 4096}}))[1].config
    assert isinstance(bigger, ReplayConfig) and bigger.tolerance == math.ceil(4 * ratio * 4096)


def test_a_sharded_plan_starts_a_replay_per_shard_and_tells_the_actors_and_the_learner(
    tmp_path: Path,
) -> None:
    processes = plan(UpConfig(out=tmp_path, actors=2, replay_shards=3, metrics_base=8000))
    names = [p.name for p in processes]
    assert names == ["router", "replay0", "replay1", "replay2", "learner", "evaluator", "actor0", "actor1"]
    parser = build_parser()
    make_keys(tmp_path / "keys", names[1:])
    parsed = {p.name: parser.parse_args(to_argv(p.config)) for p in processes}
    for process in processes:
        assert type(process.config).from_args(parsed[process.name]) == process.config
    assert [parsed[f"replay{k}"].shard for k in range(3)] == [0, 1, 2]
    assert [parsed[f"replay{k}"].dir for k in range(3)] == [tmp_path / "replay" / str(k) for k in range(3)]
    capacity = train_preset("rc2-cpu").replay_size // 3
    assert {parsed[f"replay{k}"].capacity for k in range(3)} == {capacity}  # the run's, split
    assert {parsed[n].replay_shards for n in ("learner", "actor0", "actor1")} == {3}
    ports = [p.metrics_port for p in processes[1:]]
    assert ports == [8000, 8005, 8006, 8001, 8002, 8003, 8004] and len(set(ports)) == len(ports)
    (only,) = [p for p in plan(UpConfig(out=tmp_path)) if p.role == "replay"]
    assert only.name == "replay" and isinstance(only.config, ReplayConfig) and only.config.shard is None


def test_bad_plans_are_refused_before_anything_starts(tmp_path: Path) -> None:
    with pytest.raises(TrainConfigError, match="unknown training preset"):
        plan(UpConfig(out=tmp_path, preset="rc99"))
    with pytest.raises(ValueError, match="at least one actor"):
        plan(UpConfig(out=tmp_path, actors=0))
    with pytest.raises(ValueError, match="replay shards must be in 1..64"):
        plan(UpConfig(out=tmp_path, replay_shards=0))


def test_a_port_in_use_is_named_and_nothing_starts(tmp_path: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        launcher = Launcher(UpConfig(out=tmp_path / "run", metrics_base=port), io.StringIO())
        with pytest.raises(InstructioNetError, match=f"port\\(s\\) {port} "):
            launcher.start()
    assert launcher.running == {} and not (tmp_path / "run").exists()


def test_the_command_refuses_bad_values_with_an_error_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = str(tmp_path / "run")
    fails(["up", "--preset", "rc99", "--out", out], capsys, "unknown training preset 'rc99'")
    fails(["up", "--actors", "0", "--out", out], capsys, "--actors", "1..64")
    fails(["up", "--alpha", "1.5", "--out", out], capsys, "--alpha", "[0, 1]")
    fails(["up", "--run", "a/b", "--out", out], capsys, "--run", "'/'")
    fails(["up", "--replay-shards", "65", "--out", out], capsys, "--replay-shards", "1..64")
    assert not (tmp_path / "run").exists()
