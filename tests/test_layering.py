"""The package layers: no module imports one on a higher layer, no two modules import each other.

Walks every module's imports with `ast` (function-level imports included: a lazy import up the
stack is still an upward dependency).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "rtvla"

# Lower number = lower layer. A module may import its own layer or any lower one.
LAYERS = {
    "core": 0,
    "clock": 1,
    "logs": 1,
    "scheduling": 1,
    "signals": 1,
    "flow": 2,
    "interfaces": 2,
    "wire": 2,
    "trace": 3,
    "plugins": 3,
    "model": 4,
    "robots": 4,
    "datasets": 4,
    "status": 4,
    "config": 4,
    "policies": 5,
    "training": 5,
    "runtime": 6,
    "serve": 7,
    "evaluation": 7,
    "cli": 8,
}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


MODULES = {
    ".".join(p.relative_to(ROOT.parent).with_suffix("").parts).removesuffix(".__init__")
    for p in ROOT.rglob("*.py")
}


def _imports(path: Path) -> set[str]:
    """The rtvla modules a file imports (`from pkg import mod` counts as `pkg.mod`)."""
    tree = ast.parse(path.read_text())
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("rtvla"))
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if not node.module.startswith("rtvla"):
                continue
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                out.add(sub if sub in MODULES else node.module)
    return out


def _package(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in ROOT.rglob("*.py")}


def test_every_package_has_a_layer() -> None:
    packages = {_package(m) for m in _graph()} - {None}
    assert packages <= set(LAYERS), f"unlayered packages: {sorted(packages - set(LAYERS))}"


def test_no_import_goes_up_a_layer() -> None:
    upward = []
    for module, imports in _graph().items():
        here = _package(module)
        if here is None:
            continue
        for target in imports:
            there = _package(target)
            if there is not None and LAYERS[there] > LAYERS[here]:
                upward.append(f"{module} -> {target}")
    assert not upward, "upward imports:\n" + "\n".join(sorted(upward))


def test_core_imports_nothing_of_rtvla() -> None:
    for module, imports in _graph().items():
        if _package(module) == "core":
            assert all(i.startswith("rtvla.core") for i in imports), (module, imports)


def test_no_two_modules_import_each_other() -> None:
    graph = _graph()
    pairs = sorted(
        f"{a} <-> {b}" for a, deps in graph.items() for b in deps if a < b and a in graph.get(b, ())
    )
    assert not pairs, "import cycles:\n" + "\n".join(pairs)
