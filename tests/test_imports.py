"""The import graph of common/, services/ and cli/: every arrow points down the floors, no cycles."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).parents[1]

FLOORS = (
    "common.errors",
    "common.wire",
    "common.bricks",
    "common.scene",
    "common.metrics",
    "common.data",
    "common.render",
    "common.env",
    "common.expert",
    "common.rollout",
    "common.policy",
    "common.telemetry",
    "common.train",
    "services",
    "cli",
)
"""Ground floor first: a module may import its own floor's modules and those of the floors below."""


def _modules() -> dict[str, Path]:
    found = {}
    for top in ("common", "services", "cli"):
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            found[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return found


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The project modules `name` imports anywhere in its file (function bodies and TYPE_CHECKING too)."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(
                    [*package.split(".")[: len(package.split(".")) - node.level + 1], base]
                ).strip(".")
            targets = [
                f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base for alias in node.names
            ]
        else:
            continue
        found |= {t for t in targets if t in modules and t != name}
    return found


def _floor(name: str) -> int:
    matches = [i for i, floor in enumerate(FLOORS) if name == floor or name.startswith(f"{floor}.")]
    assert matches, f"{name} is on no floor: add its package to FLOORS"
    return matches[-1]


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items() if name != "common"}


def test_every_module_is_on_a_floor_and_imports_only_its_own_floor_and_below() -> None:
    upward = [
        f"{name} (floor {FLOORS[_floor(name)]}) imports {target} (floor {FLOORS[_floor(target)]})"
        for name, targets in _graph().items()
        for target in sorted(targets)
        if target != "common" and _floor(target) > _floor(name)
    ]
    assert not upward, "\n".join(upward)


def test_the_module_graph_has_no_cycle() -> None:
    graph = _graph()
    state: dict[str, int] = {}  # 1: on the path, 2: done
    path: list[str] = []

    def visit(name: str) -> list[str] | None:
        state[name] = 1
        path.append(name)
        for target in sorted(graph.get(name, ())):
            if state.get(target) == 1:
                return [*path[path.index(target) :], target]
            if target not in state and (cycle := visit(target)):
                return cycle
        path.pop()
        state[name] = 2
        return None

    for name in sorted(graph):
        if name not in state:
            cycle = visit(name)
            assert cycle is None, " -> ".join(cycle)


def test_the_replay_service_process_imports_no_simulator_and_no_torch() -> None:
    code = (
        "import sys, cli.replay, services.replay.main; "
        "print(sorted(m for m in sys.modules if m == 'torch' or m.startswith(("
        "'common.bricks', 'common.scene', 'common.render', 'common.env', 'common.expert', 'common.data', "
        "'common.rollout', 'common.policy', 'common.metrics', 'trimesh', 'fcl', 'pyrender'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
