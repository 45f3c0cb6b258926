"""The package's layers hold (import-linter's contracts in .importlinter, over grimp's graph of
every import, those inside functions included), no module imports itself through a circle, the
CLI only parses and prints, and importing the package sets nothing up."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest
from conftest import REPO

pytestmark = pytest.mark.quick  # the whole file is in the quick tier

PACKAGE = REPO / "src" / "sma_nodes" / "sma_nodes"
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def lint_imports(config: Path, path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT_IMPORTS), "--config", str(config), "--no-cache"],
                          capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": str(path), "PATH": "/usr/bin:/bin"}, cwd=REPO)


def test_the_layers_contract_holds():
    result = lint_imports(REPO / ".importlinter", PACKAGE.parent)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "2 kept, 0 broken" in result.stdout


def test_an_upward_import_breaks_the_contract(tmp_path):
    """The same contract on a copy of the package with one core module importing the CLI (in
    a function, as the lazy imports are): it must fail, naming the import."""
    copy = tmp_path / "sma_nodes"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    (copy / "core" / "upward.py").write_text("def f():\n    from sma_nodes.cli import main\n")
    result = lint_imports(REPO / ".importlinter", tmp_path)
    assert result.returncode != 0
    assert "sma_nodes.core.upward -> sma_nodes.cli" in result.stdout


def strongly_connected(graph) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return found


def test_no_import_circle():
    assert strongly_connected(grimp.build_graph("sma_nodes")) == []


def test_the_cli_only_parses_and_prints():
    """No function of cli/ over 40 lines but the parser's table of options; cli/ imports no
    engine, bag writer or node module of its own accord beyond what a command calls."""
    for path in (PACKAGE / "cli").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.FunctionDef) and path.name != "parser.py":
                length = node.end_lineno - node.lineno + 1
                assert length <= 40, f"{path.name}:{node.name} has {length} lines"
    graph = grimp.build_graph("sma_nodes")
    for module in graph.find_descendants("sma_nodes.cli"):
        for imported in graph.find_modules_directly_imported_by(module):
            assert not imported.startswith(("sma_nodes.engine", "sma_nodes.nodes.base")), (
                module, imported)


def test_importing_the_package_sets_up_no_process_lifetime():
    code = ("import signal, threading, sys\n"
            "before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}\n"
            "import sma_nodes, sma_nodes.core, sma_nodes.cli, sma_nodes.nodes.plant\n"
            "after = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}\n"
            "assert before == after, (before, after)\n"
            "assert not [t for t in threading.enumerate() if t.name == 'sma-lifeline']\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120, env={"SMA_NODES_LIFELINE": "0", "PATH": "/usr/bin"})
    assert result.returncode == 0, result.stderr


def test_the_executables_are_setup_py_s_list():
    """setup.py's NODES (+ sma-rig) are the console scripts and what ``python -m sma_nodes``
    starts: one list."""
    from sma_nodes.__main__ import executables

    tree = ast.parse((REPO / "src" / "sma_nodes" / "setup.py").read_text())
    nodes = next(ast.literal_eval(n.value) for n in tree.body if isinstance(n, ast.Assign)
                 and getattr(n.targets[0], "id", None) == "NODES")
    found = {name: point.value for name, point in executables().items()}
    assert found == {**nodes, "sma-rig": "sma_nodes.cli:main"}
    for name in found:
        assert shutil.which(name, path=str(Path(sys.executable).parent)), name
    result = subprocess.run([sys.executable, "-m", "sma_nodes", "no-such-node"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and result.stderr.count("\n") == 1, result.stderr
