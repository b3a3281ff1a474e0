"""Service configs: the parts every service shares (its bus, its process), and a config's command line.

Each service's config (`services/<svc>/config.py`) is a frozen dataclass that states every default
once: the command's argparse defaults and help read them from the dataclass, its `from_args` builds
the config from parsed arguments (checking what the argparse types do not), `run(config)` in
`services/<svc>/main.py` runs it, and `to_argv(config)` turns it back into the `instructionet` command
line that parses to it (how `instructionet up` starts its processes).

A field's flag is `--` and its name with dashes (`min_size`: `--min-size`), unless its metadata names
another (`field(metadata=flag("--dir"))`); a bool field's flag is the one that turns its default over.
Here too are the argparse pieces the configs' flags need (`at_least`, the bus options' environment
fallbacks); `cli.args` offers them to the other commands. This module and the config modules stay
light (no torch, no zenoh at import): every command's parser reads them.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

if TYPE_CHECKING:
    from common.wire.signing import Credentials

T = TypeVar("T")

DEFAULT_PRESET = "rc2-cpu"
"""The training preset (common/train/config.py) a service reads unless --preset says otherwise."""

REPLAY_SHARDS = 1
"""The replay shards of a run unless --replay-shards says otherwise: one replay, on the unsharded keys."""

DEVICES = ("auto", "cpu", "cuda")
"""--device choices of the learner and the evaluator (auto: CUDA when there is one)."""


def at_least(low: int, high: int | None = None) -> Callable[[str], int]:
    """An argparse type: an integer >= low (and <= high), refused with a message naming the bounds."""

    def parse(text: str) -> int:
        value = int(text)  # a ValueError is argparse's "invalid int value: 'x'"
        if value < low or (high is not None and value > high):
            bounds = f">= {low}" if high is None else f"in {low}..{high}"
            raise argparse.ArgumentTypeError(f"must be an integer {bounds}, got {value}")
        return value

    parse.__name__ = "int"  # the type name argparse puts in that message
    return parse


CONNECT_ENV = "INET_CONNECT"
"""Environment variable with the router endpoints (comma-separated) when --connect is not given."""

BUS_CONFIG_ENV = "INET_BUS_CONFIG"
"""Environment variable with a zenoh client config file (TLS, mutual TLS) when --bus-config is not given."""

SIGNING_KEY_ENV = "INET_SIGNING_KEY"
"""Environment variable with the service's signing key file when --signing-key is not given."""

TRUSTED_KEYS_ENV = "INET_TRUSTED_KEYS"
"""Environment variable with the trusted public keys file when --trusted-keys is not given."""


def key_chunk(flag: str, kind: str, value: str) -> str:
    """`value` of `flag`, checked as a bus key chunk of `kind` (InstructioNetError naming the flag)."""
    from common.errors import InstructioNetError
    from common.wire import topics

    try:
        return topics.name(kind, value)
    except ValueError as exc:
        raise InstructioNetError(f"{flag}: {exc}") from None


def run_name(args: argparse.Namespace) -> str:
    """--run, checked as a bus key chunk (InstructioNetError naming what is wrong)."""
    return key_chunk("--run", "run", args.run)


def bus_config_file(args: argparse.Namespace) -> Path | None:
    """--bus-config, else $INET_BUS_CONFIG, else None; InstructioNetError for a missing or unusable file."""
    import os

    from common.errors import InstructioNetError

    found = args.bus_config or (Path(os.environ[BUS_CONFIG_ENV]) if os.environ.get(BUS_CONFIG_ENV) else None)
    if found is not None and not found.is_file():
        raise InstructioNetError(f"--bus-config: no such file {str(found)!r}")
    if found is not None:
        from common.wire.zenoh_bus import zenoh_config

        try:  # read once here, so that a broken file is an `error:` line before the service starts
            zenoh_config(mode="peer", config_file=found)
        except ValueError as exc:
            raise InstructioNetError(f"--bus-config: {exc}") from None
    return found


def key_file(args: argparse.Namespace, name: str, env: str, what: str) -> Path | None:
    """--NAME, else $ENV, else None; the file is read once here (InstructioNetError naming what is wrong)."""
    import os

    from common.errors import InstructioNetError
    from common.wire.signing import KeyFileError, Keyring, Signer

    given = getattr(args, name)
    found = given or (Path(os.environ[env]) if os.environ.get(env) else None)
    if found is not None:
        flag_name = "--" + name.replace("_", "-")
        try:
            (Signer.load if what == "signing" else Keyring.load)(found)
        except KeyFileError as exc:
            raise InstructioNetError(f"{flag_name}: {exc}") from None
    return found


def connect_endpoints(args: argparse.Namespace) -> list[str]:
    """The endpoints to connect to: --connect, else $INET_CONNECT; InstructioNetError when neither is set."""
    import os

    from common.errors import InstructioNetError

    found = args.connect or [e.strip() for e in os.environ.get(CONNECT_ENV, "").split(",") if e.strip()]
    if not found:
        raise InstructioNetError(f"give the router with --connect tcp/HOST:7447 or {CONNECT_ENV}")
    return found


def flag(name: str) -> dict[str, str]:
    """Field metadata naming the field's flag, where it is not `--` and the field's name with dashes."""
    return {"flag": name}


def flag_of(config: Any, name: str) -> str:
    """The flag of field `name` of a config (class or instance)."""
    found = next(f for f in fields(config) if f.name == name)
    return str(found.metadata.get("flag", "--" + found.name.replace("_", "-")))


def from_namespace(config: type[T], args: argparse.Namespace, **given: Any) -> T:
    """A config of the parsed flags: each field not `given` takes its flag's value as it is.

    A flag's value is at its name with underscores (`--dir`: `args.dir`), a bool field's at the
    field's name (`--argmax` stores False at `args.sample`); `given` holds what needs more than that
    (the shared parts, values checked or derived).
    """
    values = dict(given)
    for f in fields(config):  # type: ignore[arg-type]
        if f.name not in values:
            dest = f.name if isinstance(f.default, bool) else flag_of(config, f.name)[2:].replace("-", "_")
            values[f.name] = getattr(args, dest)
    return config(**values)


@dataclass(frozen=True, kw_only=True)
class BusConfig:
    """Where a service's bus goes, and who it is on it.

    Attributes:
        connect: router endpoints (`--connect`, repeatable; else $INET_CONNECT).
        run: the training run's name: the bus key prefix.
        config_file: a zenoh client config file: TLS, mutual TLS (`--bus-config`; else $INET_BUS_CONFIG).
        signing_key: the key that signs what the service publishes (`--signing-key`; else
            $INET_SIGNING_KEY; docs/wire.md, Signatures).
        trusted_keys: the public keys whose messages it accepts (`--trusted-keys`; else
            $INET_TRUSTED_KEYS); None: the unauthenticated bus.
    """

    connect: tuple[str, ...]
    run: str = "default"
    config_file: Path | None = field(default=None, metadata=flag("--bus-config"))
    signing_key: Path | None = None
    trusted_keys: Path | None = None

    def credentials(self) -> Credentials:
        """The signing key and trusted keys, read from their files."""
        from common.wire.signing import Credentials, Keyring, Signer

        return Credentials(
            Signer.load(self.signing_key) if self.signing_key else None,
            Keyring.load(self.trusted_keys) if self.trusted_keys else None,
        )

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        """--connect ENDPOINT (repeatable, default $INET_CONNECT), --bus-config FILE and --run NAME."""
        parser.add_argument(
            "--connect",
            action="append",
            default=None,
            metavar="ENDPOINT",
            help=f"router endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; default ${CONNECT_ENV})",
        )
        parser.add_argument(
            "--bus-config",
            type=Path,
            default=None,
            metavar="FILE",
            help=f"zenoh client config file: TLS, mutual TLS (default ${BUS_CONFIG_ENV}; deploy/README.md)",
        )
        parser.add_argument(
            "--run", default=BusConfig.run, help="the training run's name: the bus key prefix"
        )
        parser.add_argument(
            "--signing-key",
            type=Path,
            default=None,
            metavar="FILE",
            help=f"key that signs what this service publishes (default ${SIGNING_KEY_ENV}; docs/wire.md)",
        )
        parser.add_argument(
            "--trusted-keys",
            type=Path,
            default=None,
            metavar="FILE",
            help=f"public keys whose messages are accepted (default ${TRUSTED_KEYS_ENV}; none: "
            "the bus is unauthenticated)",
        )

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> BusConfig:
        """The bus options, with their environment fallbacks; InstructioNetError naming a bad one."""
        connect = tuple(connect_endpoints(args))
        config_file = bus_config_file(args)
        return cls(
            connect=connect,
            run=run_name(args),
            config_file=config_file,
            signing_key=key_file(args, "signing_key", SIGNING_KEY_ENV, "signing"),
            trusted_keys=key_file(args, "trusted_keys", TRUSTED_KEYS_ENV, "trusted"),
        )


@dataclass(frozen=True, kw_only=True)
class ServiceConfig:
    """The process around a service: its status lines and its Prometheus endpoint.

    Attributes:
        status_every: seconds between status lines.
        metrics_port: where /metrics is served (0: not at all); each service has its own default.
        metrics_addr: the address /metrics binds (0.0.0.0 in a container).
    """

    status_every: float = 10.0
    metrics_port: int = 0
    metrics_addr: str = "127.0.0.1"

    @staticmethod
    def add_arguments(parser: argparse.ArgumentParser, defaults: ServiceConfig) -> None:
        """--status-every SECONDS, --metrics-port PORT and --metrics-addr ADDR, defaults from `defaults`."""
        parser.add_argument(
            "--status-every", type=float, default=defaults.status_every, help="seconds between status lines"
        )
        parser.add_argument(
            "--metrics-port",
            type=at_least(0, 65535),
            default=defaults.metrics_port,
            help=f"Prometheus port (0: off; default {defaults.metrics_port})",
        )
        parser.add_argument(
            "--metrics-addr",
            default=defaults.metrics_addr,
            help="address /metrics binds (0.0.0.0 in a container)",
        )

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> ServiceConfig:
        """The service options; InstructioNetError naming what the argparse types do not check."""
        from common.errors import InstructioNetError

        if not args.status_every > 0:
            raise InstructioNetError(f"--status-every must be > 0, got {args.status_every}")
        return cls(
            status_every=args.status_every, metrics_port=args.metrics_port, metrics_addr=args.metrics_addr
        )

    @property
    def metrics_note(self) -> str:
        """', metrics on http://ADDR:PORT/metrics' where they are served, else nothing."""
        if not self.metrics_port:
            return ""
        return f", metrics on http://{self.metrics_addr}:{self.metrics_port}/metrics"


def to_argv(config: Any) -> list[str]:
    """The `instructionet` arguments that parse to `config`: its command, then a flag per field.

    Only fields that differ from their defaults are given (the command's defaults are the config's);
    a field that holds a shared part (BusConfig, ServiceConfig) gives that part's fields against the
    part this config has by default.
    """
    return [config.command, *_flags(config, None)]


def _flags(config: Any, defaults: Any) -> list[str]:
    if not is_dataclass(config) or isinstance(config, type):
        raise TypeError(f"not a config: {config!r}")
    argv: list[str] = []
    for f in fields(config):
        value = getattr(config, f.name)
        if defaults is not None:
            default = getattr(defaults, f.name)
        else:
            default = f.default if f.default_factory is MISSING else f.default_factory()
        if is_dataclass(value):
            argv += _flags(value, None if default is MISSING else default)
            continue
        if default is not MISSING and value == default:
            continue
        name = flag_of(config, f.name)
        if isinstance(value, bool):
            argv.append(name)  # the flag that turns the default over
        elif isinstance(value, tuple | list):
            for item in value:
                argv += [name, str(item)]
        elif isinstance(value, dict):  # NAME=VALUE,... (`--mode-weights`)
            argv += [name, ",".join(f"{k}={v}" for k, v in value.items())]
        elif value is not None:
            argv += [name, str(value)]
    return argv
