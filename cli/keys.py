"""`instructionet keys DIR NAME...`: signing keys for bus services, and the trusted keys that name them."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """The `keys` command."""
    p = subparsers.add_parser(
        "keys",
        help="make signing keys for bus services (and DIR/trusted.json)",
        description="A new Ed25519 signing key DIR/NAME.key (mode 0600) for each NAME that DIR lacks, and "
        "DIR/trusted.json with the public key of every key in DIR. A name's leading letters are its "
        "role (learner, replay, evaluator, actor: actor0, actor-box2); an actor's key may send only "
        "its own batches. Give a service its key with --signing-key and trusted.json with "
        "--trusted-keys (docs/wire.md, Signatures). `instructionet up` makes its own in RUN/keys/.",
    )
    p.add_argument("dir", type=Path, help="the keys folder (made 0700 if missing)")
    p.add_argument("names", nargs="+", metavar="NAME", help="key names, e.g. learner replay actor0")
    p.set_defaults(func=_keys)


def _keys(args: argparse.Namespace) -> int:
    from common.wire.signing import TRUSTED_FILE, make_keys

    before = {path.name for path in args.dir.glob("*.key")} if args.dir.is_dir() else set()
    paths = make_keys(args.dir, args.names)
    for name, path in paths.items():
        print(f"{path}: {'kept' if path.name in before else 'new'} key {name}")
    print(f"{args.dir / TRUSTED_FILE}: the trusted public keys of every key in {args.dir}")
    return 0
