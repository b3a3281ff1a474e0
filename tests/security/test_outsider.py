"""The attacker is an outsider: attacker.py imports nothing of the project, only what a stranger has."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ATTACKER = Path(__file__).with_name("attacker.py")
ALLOWED = {"zenoh", "msgpack", "zstandard", "numpy", "cryptography", "__future__"}
PROJECT = {"common", "services", "cli", "bench", "tests"}


def _imported(tree: ast.AST) -> set[str]:
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"a relative import at line {node.lineno}"
            assert node.module is not None
            found.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "id", getattr(node.func, "attr", "")) in {
            "__import__",
            "import_module",
        }:
            raise AssertionError(f"a dynamic import at line {node.lineno}")
    return found


def test_the_attacker_imports_only_the_standard_library_and_the_wire_libraries() -> None:
    imported = _imported(ast.parse(ATTACKER.read_text(encoding="utf-8")))
    assert not imported & PROJECT, imported & PROJECT
    outside = imported - ALLOWED - set(sys.stdlib_module_names)
    assert not outside, f"attacker.py imports {sorted(outside)}"
    assert {"zenoh", "msgpack"} <= imported


def test_the_check_catches_project_imports() -> None:
    for source in ("import common.wire.codec", "from services.replay import core", "from cli import main"):
        assert _imported(ast.parse(source)) & PROJECT
