"""The package graph: no import circles, the design's import rules, every module importable alone.

The graph is read from the source (ast): every import that runs (at module level or inside a
function; not those under ``if TYPE_CHECKING:``, which only the type checker follows), between
the project's own modules. An import of a module's own ancestor package is not an edge: Python
initialises a package before its modules, whatever imports what.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from collections.abc import Iterator, Mapping
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("wire", "netem", "agent", "world", "scenarios", "rolecast")


def _modules() -> dict[str, Path]:
    found = {}
    for top in PACKAGES:
        for path in sorted((ROOT / top).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if parts[-1] != "__main__":
                found[".".join(parts)] = path
    return found


MODULES = _modules()


def _runtime_imports(tree: ast.AST) -> Iterator[str]:
    """Dotted names imported by statements that run (TYPE_CHECKING blocks skipped)."""
    for node in ast.iter_child_nodes(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            yield from (name for child in node.orelse for name in _runtime_imports(child))
            continue
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.module
            yield from (f"{node.module}.{alias.name}" for alias in node.names)
        yield from _runtime_imports(node)


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for name, path in MODULES.items():
        deps = set(_runtime_imports(ast.parse(path.read_text())))
        graph[name] = {
            d for d in deps if d in MODULES and d != name and not name.startswith(d + ".")
        }
    return graph


def _cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def _subsystem(module: str) -> str:
    """`rolecast.team.launcher` -> `rolecast.team`; `agent.tasks.search.flows` -> `agent.tasks`;
    top-level modules belong to their package (`rolecast.seeds` -> `rolecast`)."""
    parts = module.split(".")
    if (
        parts[0] in ("rolecast", "agent")
        and len(parts) > 1
        and (ROOT / parts[0] / parts[1]).is_dir()
    ):
        return ".".join(parts[:2])
    return parts[0]


def test_the_graph_sees_imports_and_skips_type_checking_ones() -> None:
    tree = ast.parse(
        textwrap.dedent(
            """
            from typing import TYPE_CHECKING
            import wire.codec
            if TYPE_CHECKING:
                from world.sim import WorldSim
            def f():
                from agent.engine import RoleEngine
            """
        )
    )
    names = set(_runtime_imports(tree))
    assert {"wire.codec", "agent.engine", "agent.engine.RoleEngine"} <= names
    assert "world.sim" not in names
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_module_imports_itself_round_a_circle() -> None:
    assert _cycles(_graph()) == []


def test_subsystems_form_layers() -> None:
    graph: dict[str, set[str]] = {}
    for module, deps in _graph().items():
        here = _subsystem(module)
        graph.setdefault(here, set()).update(_subsystem(d) for d in deps if _subsystem(d) != here)
    assert _cycles(graph) == []
    # the design's rules: agent and world speak only wire messages; the cores import no shell
    assert not graph["agent"] & {"world", "rolecast"}
    assert not graph["agent.tasks"] & {"world", "rolecast"}
    assert not graph["world"] & {"agent", "agent.tasks", "rolecast"}
    for core in ("wire", "netem", "scenarios"):
        assert not graph[core] & {"agent", "agent.tasks", "world", "rolecast"}, core


def test_each_heavy_dependency_has_one_import_site() -> None:
    sites: dict[str, set[str]] = {"zenoh": set(), "pymunk": set(), "rerun": set()}
    for name, path in MODULES.items():
        for dep in _runtime_imports(ast.parse(path.read_text())):
            top = dep.split(".")[0]
            if top in sites:
                sites[top].add(name)
    assert sites["pymunk"] == {"world.physics"}
    assert sites["rerun"] == {"rolecast.recording.recorder"}
    assert sites["zenoh"] <= {"wire.zenoh_bus", "wire.zenoh_floor"}


IMPORT_EACH = """
import importlib, os, sys, traceback
failed = []
for name in sys.argv[1:]:
    pid = os.fork()
    if pid == 0:
        try:
            importlib.import_module(name)
        except BaseException:
            traceback.print_exc()
            os._exit(1)
        os._exit(0)
    if os.waitpid(pid, 0)[1] != 0:
        failed.append(name)
print("FAILED", " ".join(failed))
"""


def _python(code: str, *args: str) -> subprocess.CompletedProcess[str]:
    """Run `code` in a fresh interpreter from the repository root (it must exit 0)."""
    return subprocess.run(
        [sys.executable, "-c", code, *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=100,
        check=True,
    )


@pytest.mark.parametrize("top", PACKAGES)
def test_every_module_imports_alone(top: str) -> None:
    """Each module in a process that has imported nothing of the project: a child forked from
    an interpreter that has run only the standard library's import machinery."""
    names = sorted(n for n in MODULES if n.split(".")[0] == top)
    out = _python(IMPORT_EACH, *names)
    assert out.stdout.strip() == "FAILED", out.stdout + out.stderr[-3000:]
    assert len(names) > 0


LOADED = """
import runpy, sys
try:
    runpy.run_module(sys.argv.pop(1), run_name="__main__")  # no arguments: usage, exit 2
except SystemExit:
    pass
heavy = ("ssl", "numpy", "pymunk", "pydantic", "typer", "rich", "rerun", "tomllib")
print(" ".join(m for m in heavy if sys.modules.get(m) is not None))
"""


@pytest.mark.parametrize("entry", ["agent", "wire.zenoh_floor"])
def test_the_lean_processes_load_nothing_they_do_not_use(entry: str) -> None:
    """A robot process (``python -m agent``) and the bare peer standing in for one load Zenoh,
    asyncio and the project's modules, and none of the heavy ones a robot never uses."""
    out = _python(LOADED, entry)
    assert out.stdout.strip() == "", out.stdout + out.stderr[-3000:]
    assert "usage" in out.stderr  # it got as far as its main, with every import done
