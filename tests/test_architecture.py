"""The layout the README's architecture section promises, checked on the source tree.

* imports run one way: no cycle between modules (lazy and ``TYPE_CHECKING``
  imports included), none between packages, and no module imports a layer
  above its own;
* no two modules share a file name (``__init__.py`` and ``base.py`` aside);
* no file over 400 lines, at most six modules directly in ``tmpc/``;
* the public API of ``tmpc/__init__.py`` resolves, and importing it is light.
"""

from __future__ import annotations

import ast
import collections
import subprocess
import sys
from pathlib import Path

import pytest

import tmpc
from tmpc.config import REPO_ROOT

PACKAGE = REPO_ROOT / "tmpc"

#: The layers in data-flow order; a module may import its own layer or one listed before it.
LAYERS = (
    "tmpc.errors",
    "tmpc.config",
    "tmpc.provenance",
    "tmpc.paper",
    "tmpc.qp",
    "tmpc.mpc",
    "tmpc.robots",
    "tmpc.solvers",
    "tmpc.datasets",
    "tmpc.learn",
    "tmpc.control",
    "tmpc.nmpc",
    "tmpc.experiments",
    "tmpc.outputs",
    "tmpc.cli",
)


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(REPO_ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The tmpc module importing ``name`` runs last (a compiled extension: its package)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def _imports(module: str, path: Path) -> set[str]:
    """Every tmpc module ``module`` imports, wherever the import statement stands."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, base] if base else anchor)
            names = [
                f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names
            ]
        for name in names:
            target = _resolve(name) if name.split(".")[0] == "tmpc" else None
            if target is not None and target != module:
                found.add(target)
    return found


EDGES = {module: _imports(module, path) for module, path in MODULES.items()}


def _node(module: str) -> str:
    """The package a module belongs to; a module directly in ``tmpc/`` is its own node."""
    path = MODULES[module]
    if path.name == "__init__.py" or module.count(".") == 1:
        return module
    return module.rpartition(".")[0]


def _cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one member (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    for root in sorted(edges):
        if root in index:
            continue
        work = [(root, iter(sorted(edges.get(root, ()))))]
        index[root] = low[root] = len(index)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    return cycles


def _layer(module: str) -> int | None:
    matches = [
        i for i, layer in enumerate(LAYERS) if module == layer or module.startswith(layer + ".")
    ]
    return max(matches, key=lambda i: len(LAYERS[i])) if matches else None


def test_cycle_finder_finds_a_planted_cycle() -> None:
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycle_between_modules() -> None:
    assert _cycles(EDGES) == []


def test_no_import_cycle_between_packages() -> None:
    packages: dict[str, set[str]] = collections.defaultdict(set)
    for module, targets in EDGES.items():
        packages[_node(module)] |= {_node(t) for t in targets if _node(t) != _node(module)}
    assert _cycles(dict(packages)) == []


def test_every_module_belongs_to_a_layer() -> None:
    assert [m for m in MODULES if m != "tmpc" and _layer(m) is None] == []


def test_imports_run_down_the_layers() -> None:
    upward = [
        f"{module} -> {target}"
        for module, targets in EDGES.items()
        for target in targets
        if module != "tmpc" and _layer(target) is not None and _layer(target) > _layer(module)
    ]
    assert upward == []


def test_no_two_modules_share_a_file_name() -> None:
    names = collections.Counter(
        p.name for p in MODULES.values() if p.name not in ("__init__.py", "base.py")
    )
    assert {name: n for name, n in names.items() if n > 1} == {}


def test_files_are_at_most_400_lines() -> None:
    long = {
        str(p.relative_to(REPO_ROOT)): n
        for p in PACKAGE.rglob("*.py")
        if (n := len(p.read_text().splitlines())) > 400
    }
    assert long == {}


def test_at_most_six_modules_directly_in_the_package() -> None:
    assert len(list(PACKAGE.glob("*.py"))) <= 6


@pytest.mark.parametrize("name", tmpc.__all__)
def test_public_name_resolves(name: str) -> None:
    assert getattr(tmpc, name) is not None


def test_importing_tmpc_loads_no_backend_and_no_torch() -> None:
    code = (
        "import sys, tmpc\n"
        "heavy = {'torch', 'daqp', 'cvxopt', 'highspy', 'proxsuite', 'sklearn', 'casadi'}\n"
        "print(sorted(heavy & set(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
