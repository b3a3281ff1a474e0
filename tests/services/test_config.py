"""Service configs: every default stated once, command lines that parse back to their config, rejections."""

from __future__ import annotations

import ast
import inspect
import logging
import re
from dataclasses import MISSING, fields, is_dataclass
from pathlib import Path
from typing import Any

import pytest
from prometheus_client import CollectorRegistry, Counter

from cli import build_parser
from common.train.learner import LearnerCore
from services.actor.config import ActorConfig
from services.actor.core import ActorCore
from services.actor.outbox import MAX_PENDING
from services.config import BusConfig, ServiceConfig, flag_of, to_argv
from services.evaluator.config import EvaluatorConfig
from services.evaluator.service import EvaluatorService
from services.host import Rejections
from services.launcher.config import UpConfig
from services.learner.config import LearnerConfig
from services.replay.config import ReplayConfig
from services.router.config import RouterConfig

ROOT = Path(__file__).resolve().parents[2]
SOURCES = sorted([*(ROOT / "cli").rglob("*.py"), *(ROOT / "services").rglob("*.py")])
CONFIG_MODULES = {ROOT / "services" / "config.py", *(ROOT / "services").glob("*/config.py")}
SERVICES = (ActorConfig, ReplayConfig, LearnerConfig, EvaluatorConfig, RouterConfig)
CONFIGS = (BusConfig, ServiceConfig, *SERVICES, UpConfig)
COMMAND_MODULES = {
    ROOT / "cli" / "actor.py": ActorConfig,
    ROOT / "cli" / "replay.py": ReplayConfig,
    ROOT / "cli" / "learner.py": LearnerConfig,
    ROOT / "cli" / "evaluator.py": EvaluatorConfig,
    ROOT / "cli" / "router.py": RouterConfig,
    ROOT / "cli" / "up.py": UpConfig,
    ROOT / "services" / "config.py": BusConfig,
}
"""The modules that add a config's flags to a parser."""

LIBRARY_DEFAULTS = {
    ("services/actor/core.py", "batch_size"): (ActorCore, ActorConfig),
    ("services/evaluator/service.py", "every"): (EvaluatorService, EvaluatorConfig),
}
"""Library classes that keep a default of their own for callers without a config (tests, benches):
allowed where they are, and checked below to say what the config says."""

SCOPES = {UpConfig: ("cli/up.py", "services/launcher/")}
"""Where a config's field names mean its fields: elsewhere `seed=0` is a dataset's or a sampler's seed."""

NOT_FLAGS = {"bus", "service", "extra"}
"""Fields that are no flag: the shared parts (their fields are), and up's per-service overrides."""

INDEPENDENT = {("threads", 1)}
"""The same literal stated by several configs, each a setting of its own (each service's torch threads)."""


def _numbers(config: type) -> list[tuple[str, int | float]]:
    """(field, default) of the numeric defaults of a config, its shared parts' defaults included."""
    found: list[tuple[str, int | float]] = []
    for f in fields(config):
        if is_dataclass(f.default):
            found += [(g.name, getattr(f.default, g.name)) for g in fields(f.default)]
        elif f.default is not MISSING:
            found.append((f.name, f.default))
    return [(n, v) for n, v in found if isinstance(v, int | float) and not isinstance(v, bool)]


def _literal(value: int | float) -> str:
    """A regex for the value as Python source writes it: 50, 10.0 or 10, 32768 or 32_768."""
    forms = {repr(value)} | ({repr(int(value))} if isinstance(value, float) and value.is_integer() else set())
    return "(?:" + "|".join("_?".join(re.escape(c) for c in form) for form in forms) + ")"


def _restated(config: type, sources: list[Path] = SOURCES) -> list[str]:
    owner = Path(inspect.getsourcefile(config) or "").resolve()
    found = []
    for name, value in _numbers(config):
        literal = _literal(value)
        flag = "--" + name.replace("_", "-")
        patterns = [
            # `name: int = 50` (a field or a parameter), `name=50` (a keyword argument)
            re.compile(rf"\b{name}\s*(?::[^=\n]*)?=(?!=)\s*{literal}(?![\w.])"),
            # `"--name", "50"` (a hand-built command line)
            re.compile(rf"[\"']{re.escape(flag)}[\"']\s*,\s*[\"']{literal}[\"']"),
        ]
        for path in sources:
            relative = path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else path.name
            if path in CONFIG_MODULES or path == owner or (relative, name) in LIBRARY_DEFAULTS:
                continue
            if config in SCOPES and not relative.startswith(SCOPES[config]):
                continue
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if any(p.search(line) for p in patterns):
                    where = f"{relative}:{number}: {line.strip()}"
                    found.append(f"{config.__name__}.{name} = {value!r} restated at {where}")
    return found


@pytest.mark.parametrize("config", CONFIGS, ids=lambda c: c.__name__)
def test_no_default_is_restated_outside_the_config_modules(config: type) -> None:
    assert _restated(config) == []


def test_the_check_finds_a_restated_default(tmp_path: Path) -> None:
    planted = tmp_path / "plan.py"
    planted.write_text(
        '    publish_every: int = 50\n    args = ["--min-size", "1024"]\n    run(metrics_port=9103, x=1)\n'
    )
    assert len(_restated(LearnerConfig, [planted])) == 2 and len(_restated(ReplayConfig, [planted])) == 1


def _config_literals() -> dict[tuple[str, object], list[str]]:
    """(field, literal default) -> the config classes stating it, over every config module."""
    stated: dict[tuple[str, object], list[str]] = {}
    for path in sorted(CONFIG_MODULES):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if not isinstance(node, ast.ClassDef):
                continue
            for item in node.body:
                if not (isinstance(item, ast.AnnAssign) and isinstance(item.target, ast.Name) and item.value):
                    continue
                values: list[tuple[str, ast.expr]] = [(item.target.id, item.value)]
                if isinstance(item.value, ast.Call):  # field(default=...) or a shared part's own values
                    values = [
                        (k.arg if k.arg != "default" else item.target.id, k.value)
                        for k in item.value.keywords
                        if k.arg
                    ]
                for name, value in values:
                    if isinstance(value, ast.Constant) and type(value.value) in (int, float):
                        stated.setdefault((name, value.value), []).append(f"{path.parent.name}.{node.name}")
    return stated


def test_config_modules_state_each_default_in_one_class() -> None:
    twice = {k: v for k, v in _config_literals().items() if len(v) > 1 and k not in INDEPENDENT}
    assert twice == {}, "state it once and read it from there (UpConfig.min_size = ReplayConfig.min_size)"
    assert ("min_size", 1024) in _config_literals()


def _add_arguments(path: Path) -> list[tuple[str, dict[str, ast.expr]]]:
    """(flag, keywords) of every parser.add_argument("--flag", ...) call in a module."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "add_argument" and node.args:
            first = node.args[0]
            if isinstance(first, ast.Constant) and isinstance(first.value, str):
                found.append((first.value, {k.arg: k.value for k in node.keywords if k.arg}))
    return found


@pytest.mark.parametrize("path", sorted(COMMAND_MODULES), ids=lambda p: p.name)
def test_flag_defaults_and_help_read_the_config(path: Path) -> None:
    config = COMMAND_MODULES[path]
    parts = [config] if config in (RouterConfig, UpConfig) else [config, BusConfig, ServiceConfig]
    flags = {flag_of(part, f.name): f for part in parts for f in fields(part) if f.name not in NOT_FLAGS}
    numbers = dict(_numbers(config))
    checked = set()
    for name, keywords in _add_arguments(path):
        if name not in flags:
            continue
        checked.add(name)
        default = keywords.get("default")
        field = f"{config.__name__}.{flags[name].name}"
        assert not (isinstance(default, ast.Constant) and default.value is not None), (
            f"{path.name} {name}: default={ast.unparse(default)} restates {field}"
        )
        value = numbers.get(flags[name].name)
        help_text = keywords.get("help")
        if value is not None and isinstance(help_text, ast.Constant):
            assert not re.search(rf"(?<![\w.]){_literal(value)}(?![\w.])", str(help_text.value)), (
                f"{path.name} {name}: its help states the default {value!r}; read it from the config"
            )
    assert checked >= {flag_of(config, f.name) for f in fields(config) if f.name not in NOT_FLAGS}


def test_library_defaults_say_what_the_configs_say() -> None:
    for (_, name), (library, config) in LIBRARY_DEFAULTS.items():
        assert inspect.signature(library).parameters[name].default == getattr(config, name)
    assert MAX_PENDING == ActorConfig.max_pending
    core = inspect.signature(LearnerCore).parameters
    assert core["publish_every"].default == LearnerConfig.publish_every
    assert core["checkpoint_every"].default == LearnerConfig.checkpoint_every
    assert core["device"].default == LearnerConfig.device


BUS = BusConfig(connect=("tcp/127.0.0.1:1", "tcp/127.0.0.1:2"), run="r1")
SAMPLES: list[Any] = [
    ActorConfig(bus=BUS),
    ActorConfig(
        bus=BUS,
        preset="rc4-cpu",
        envs=3,
        alpha=0.25,
        mixture="episode",
        batch_size=16,
        max_pending=2,
        name="a1",
        seed=7,
        threads=2,
        service=ServiceConfig(status_every=0.5, metrics_port=0, metrics_addr="0.0.0.0"),
    ),
    ReplayConfig(bus=BUS, folder=Path("r")),
    ReplayConfig(
        bus=BUS,
        folder=Path("r"),
        capacity=10,
        samples_per_insert=2.5,
        min_size=3,
        tolerance=4,
        name="r2",
        mode_weights={"insert": 2.0, "assemble": 3.5},
    ),
    LearnerConfig(bus=BUS, folder=Path("l")),
    LearnerConfig(
        bus=BUS,
        folder=Path("l"),
        device="cpu",
        publish_every=1,
        checkpoint_every=2,
        batch_size=4,
        threads=3,
        compile=True,
        service=ServiceConfig(metrics_port=9999),
    ),
    EvaluatorConfig(bus=BUS, folder=Path("e")),
    EvaluatorConfig(
        bus=BUS,
        folder=Path("e"),
        episodes=2,
        every=3,
        dataset="rc-4",
        sample=True,
        labels=False,
        device="cpu",
    ),
    RouterConfig(),
    RouterConfig(listen=("tcp/127.0.0.1:7000", "tcp/127.0.0.1:7001")),
]


@pytest.mark.parametrize("config", SAMPLES, ids=lambda c: f"{c.command}:{' '.join(to_argv(c)[1:])}"[:60])
def test_a_command_line_parses_back_to_its_config(
    config: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("INET_CONNECT", raising=False)
    monkeypatch.delenv("INET_BUS_CONFIG", raising=False)
    args = build_parser().parse_args(to_argv(config))
    assert args.command == config.command
    assert type(config).from_args(args) == config


def test_only_what_differs_from_the_defaults_is_on_the_command_line() -> None:
    assert to_argv(ReplayConfig(bus=BUS, folder=Path("r"))) == [
        *("replay", "--connect", "tcp/127.0.0.1:1", "--connect", "tcp/127.0.0.1:2", "--run", "r1"),
        *("--dir", "r"),
    ]
    assert to_argv(EvaluatorConfig(bus=BUS, folder=Path("e"), labels=False))[-1] == "--no-labels"
    assert to_argv(LearnerConfig(bus=BUS, folder=Path("l"), service=ServiceConfig(metrics_port=0)))[-2:] == [
        "--metrics-port",
        "0",
    ]
    assert to_argv(RouterConfig()) == ["router"]


def test_the_defaults_are_what_the_commands_give() -> None:
    parser = build_parser()
    assert UpConfig.from_args(parser.parse_args(["up"])) == UpConfig(out=Path("runs/up"))
    assert (UpConfig.min_size, UpConfig.publish_every) == (ReplayConfig.min_size, LearnerConfig.publish_every)
    assert (UpConfig.eval_every, UpConfig.eval_episodes) == (EvaluatorConfig.every, EvaluatorConfig.episodes)
    ports = [c.service.metrics_port for c in (ReplayConfig, LearnerConfig, EvaluatorConfig, ActorConfig)]
    assert ports == list(range(UpConfig.metrics_base, UpConfig.metrics_base + 4))  # up's layout


def test_rejections_count_export_and_log(caplog: pytest.LogCaptureFixture) -> None:
    registry = CollectorRegistry()
    metric = Counter("inet_test_rejected", "Messages refused, by reason", ["reason"], registry=registry)
    rejected = Rejections(metric, logging.getLogger("services.test"))
    assert rejected["bad_field"] == 0 and "bad_field" not in rejected and dict(rejected) == {}
    with caplog.at_level(logging.INFO, logger="services.test"):
        rejected.record("overloaded", "left batch %s unacknowledged", "a/1", level=logging.INFO)
        rejected.record("overloaded")
        rejected.record("not_msgpack", "rejected a sample reply: %s", "bad bytes")
    assert dict(rejected) == {"overloaded": 2, "not_msgpack": 1} and sum(rejected.values()) == 3
    assert registry.get_sample_value("inet_test_rejected_total", {"reason": "overloaded"}) == 2
    assert [(r.levelname, r.getMessage()) for r in caplog.records] == [
        ("INFO", "left batch a/1 unacknowledged"),
        ("WARNING", "rejected a sample reply: bad bytes"),
    ]


def test_rejections_are_logged_at_most_once_per_reason_per_interval(caplog: pytest.LogCaptureFixture) -> None:
    registry = CollectorRegistry()
    metric = Counter("inet_test_rejected", "Messages refused, by reason", ["reason"], registry=registry)
    now = [100.0]
    rejected = Rejections(metric, logging.getLogger("services.flood"), log_every=10.0, clock=lambda: now[0])
    with caplog.at_level(logging.INFO, logger="services.flood"):
        for _ in range(5_000):  # a flood of garbage: all counted, one line
            rejected.record("not_msgpack", "rejected a message on %s: %s", "inet/x", "junk")
        rejected.record("bad_field", "rejected a message on %s: %s", "inet/x", "field")  # another reason
        now[0] += 10.0
        rejected.record("not_msgpack", "rejected a message on %s: %s", "inet/x", "junk")
    assert rejected["not_msgpack"] == 5_001 and rejected["bad_field"] == 1
    assert registry.get_sample_value("inet_test_rejected_total", {"reason": "not_msgpack"}) == 5_001
    assert [r.getMessage() for r in caplog.records] == [
        "rejected a message on inet/x: junk",
        "rejected a message on inet/x: field",
        "rejected a message on inet/x: junk (and 4999 more not_msgpack since the last line)",
    ]


def test_key_flags_and_their_environment_fallbacks_read_the_files(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from common.errors import InstructioNetError
    from common.wire.signing import make_keys
    from services.host import security_notes

    keys = make_keys(tmp_path / "keys", ["learner"])
    parser = build_parser()
    argv = ["learner", "--connect", "tcp/127.0.0.1:7447", "--dir", str(tmp_path / "l")]
    plain = BusConfig.from_args(parser.parse_args(argv))
    assert plain.signing_key is None and plain.trusted_keys is None
    assert [n for n in security_notes(plain, plain.credentials()) if "unauthenticated" in n]
    monkeypatch.setenv("INET_SIGNING_KEY", str(keys["learner"]))
    monkeypatch.setenv("INET_TRUSTED_KEYS", str(tmp_path / "keys" / "trusted.json"))
    signed = BusConfig.from_args(parser.parse_args(argv))
    assert signed.signing_key == keys["learner"]
    credentials = signed.credentials()
    assert credentials.authenticated and credentials.signer is not None
    assert security_notes(signed, credentials) == []
    keys["learner"].chmod(0o644)
    assert "readable by others" in security_notes(signed, credentials)[0]
    (tmp_path / "bad.key").write_text("{}")
    with pytest.raises(InstructioNetError, match="--signing-key: .*bad.key"):
        BusConfig.from_args(parser.parse_args([*argv, "--signing-key", str(tmp_path / "bad.key")]))
    with pytest.raises(InstructioNetError, match="--trusted-keys: .*cannot read"):
        BusConfig.from_args(parser.parse_args([*argv, "--trusted-keys", str(tmp_path / "none.json")]))
