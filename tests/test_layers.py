"""The packages' imports only point down: each may import the ones listed for it and no other,
and the graph has no cycle (so a newcomer can read the layers bottom up). Imports inside
functions count too; what it cannot see is an import by name at run time
(`importlib.import_module`). A new dependency is a change of this table, made on purpose."""

from __future__ import annotations

import ast
from functools import cache
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

SLOSH = Path(__file__).resolve().parents[1] / "slosh"
# package (or top-level module) -> the slosh packages it may import; `slosh` itself (its
# version) is open to all
ALLOWED: dict[str, set[str]] = {
    "__init__": set(),  # slosh itself: its version, nothing else
    "scenario": set(),
    "stored_history": set(),
    "provenance": set(),
    "settings": set(),
    "presets": {"scenario"},
    "engine": {"entry", "scenario"},
    "entry": set(),  # the entry phase (point masses to the ground): SciPy and pymsis alone
    "store": {"stored_history"},
    "sweeps": {"presets", "provenance", "scenario"},
    "plots": {"stored_history", "sweeps"},
    "execution": {"engine", "provenance", "scenario", "settings", "store", "sweeps"},
    "worker": {"engine", "execution", "settings", "store"},
    "executors": {"engine", "execution", "provenance", "settings", "store"},
    "app": {
        "engine",
        "executors",
        "plots",
        "presets",
        "provenance",
        "scenario",
        "settings",
        "store",
        "sweeps",
    },
    "client": set(),
    "cli": {"app", "client", "engine", "executors", "presets", "scenario", "settings", "store", "sweeps"},
}


def _is_module(name: str) -> bool:
    return (SLOSH / name).is_dir() or (SLOSH / f"{name}.py").is_file()


def imported_packages(path: Path) -> set[str]:
    """The slosh packages a module imports, relative imports resolved, at any depth of it."""
    parts = path.relative_to(SLOSH.parent).with_suffix("").parts
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(parts[: len(parts) - node.level] + ((node.module,) if node.module else ()))
            module = base if node.level else node.module or ""
            if module == "slosh":  # `from slosh import store` imports a package; `__version__` none
                names = [f"slosh.{a.name}" for a in node.names if _is_module(a.name)]
            else:
                names = [module]
        else:
            continue
        out |= {name.split(".")[1] for name in names if name.startswith("slosh.")}
    return out


@cache  # one parse of the sources for all the tests (0.5 s each)
def graph() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for path in SLOSH.rglob("*.py"):
        package = path.relative_to(SLOSH).with_suffix("").parts[0]  # slosh/__init__.py: "__init__"
        edges.setdefault(package, set()).update(imported_packages(path) - {package})
    return edges


def test_every_package_is_in_the_table():
    assert set(graph()) == set(ALLOWED)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_a_package_imports_only_what_is_below_it(package):
    assert graph()[package] <= ALLOWED[package], graph()[package] - ALLOWED[package]


def test_the_layers_have_no_cycle():
    try:
        order = list(TopologicalSorter(ALLOWED).static_order())
    except CycleError as cycle:  # pragma: no cover - the failure's message
        pytest.fail(f"the allowed imports have a cycle: {cycle.args[1]}")
    assert order.index("engine") < order.index("execution") < order.index("worker")
