"""The router's config: `instructionet router` parses to it, `services.router.main.run` runs it."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from common.errors import InstructioNetError
from services.config import flag

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
"""Where the router listens when neither --listen nor a config file says: this box only. Listening on
every interface is a choice (`--listen tcp/0.0.0.0:7447`): on the plain bus any client that reaches it
may publish weights and transitions (deploy/README.md)."""


class RouterError(InstructioNetError, RuntimeError):
    """A router that cannot start: a bad config file, or an endpoint it cannot listen on."""


@dataclass(frozen=True, kw_only=True)
class RouterConfig:
    """The zenoh router.

    Attributes:
        listen: endpoints to listen on (None: DEFAULT_LISTEN, or the config file's own).
        config_file: a zenoh config file (json5): TLS, access control (`--config`).
    """

    command: ClassVar[str] = "router"

    listen: tuple[str, ...] | None = None
    config_file: Path | None = field(default=None, metadata=flag("--config"))

    @property
    def endpoints(self) -> tuple[str, ...]:
        """Where it listens: `listen`, else the config file's endpoints (none here), else DEFAULT_LISTEN."""
        if self.listen is not None:
            return self.listen
        return () if self.config_file is not None else (DEFAULT_LISTEN,)

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RouterConfig:
        """The config `instructionet router` was given; RouterError for a config file that is not there."""
        if args.config is not None and not args.config.is_file():
            raise RouterError(f"--config {args.config}: no such file")
        return cls(listen=None if args.listen is None else tuple(args.listen), config_file=args.config)
