"""The package has no import cycle, counting imports inside functions (STYLE.md: a lower
layer never imports an upper one, not even lazily).

The graph is read from the source with ``ast`` (every ``import``/``from ... import``
anywhere in a module, relative ones resolved), so a lazy import that would only run
on some call path counts like a top-level one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import openmm_kernelbd

PACKAGE_ROOT = Path(openmm_kernelbd.__file__).resolve().parent
PACKAGE = "openmm_kernelbd"


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE_ROOT.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def package_modules() -> dict[str, Path]:
    return {module_name(path): path for path in sorted(PACKAGE_ROOT.rglob("*.py"))}


def _resolve(module: str, is_package: bool, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def imported_modules(module: str, path: Path, known: set[str]) -> set[str]:
    """The package modules that ``module`` imports anywhere in its source."""
    is_package = path.name == "__init__.py"
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = _resolve(module, is_package, node)
            # ``from pkg import name``: name may be a submodule or an attribute of pkg
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in known else base for alias in node.names]
        else:
            continue
        for target in targets:
            # ``import a.b.c`` runs a, a.b and a.b.c; the edge that matters is the deepest one
            while target and target not in known:
                target = target.rpartition(".")[0]
            if target.startswith(PACKAGE) and target != module:
                found.add(target)
    return found


def import_graph() -> dict[str, set[str]]:
    modules = package_modules()
    known = set(modules)
    graph = {name: imported_modules(name, path, known) for name, path in modules.items()}
    # A package's ``__init__`` runs before any of its submodules; importing a.b imports a.
    # That edge is not a cycle risk by itself (Python finishes a's __init__ first), so the
    # graph keeps only what the source says.
    return graph


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every elementary cycle's strongly connected component (Tarjan), as sorted lists."""
    index, low, stack, on_stack, components = {}, {}, [], set(), []

    def visit(node):
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for nxt in sorted(graph.get(node, ())):
            if nxt not in index:
                visit(nxt)
                low[node] = min(low[node], low[nxt])
            elif nxt in on_stack:
                low[node] = min(low[node], index[nxt])
        if low[node] == index[node]:
            component = []
            while True:
                top = stack.pop()
                on_stack.discard(top)
                component.append(top)
                if top == node:
                    break
            if len(component) > 1:
                components.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            visit(node)
    return components


def test_the_package_has_no_import_cycle():
    cycles = find_cycles(import_graph())
    assert not cycles, "import cycles (imports inside functions count): " + "; ".join(" <-> ".join(c) for c in cycles)


#: Modules a force may not import, even lazily: forces sit below scenes, workflows and runs.
ABOVE_THE_FORCES = ("openmm_kernelbd.scenes", "openmm_kernelbd.workflows", "openmm_kernelbd.running",
                    "openmm_kernelbd.cli", "openmm_kernelbd.stability", "openmm_kernelbd.export")


def test_forces_import_nothing_above_them():
    graph = import_graph()
    offending = {module: sorted(t for t in targets if t.startswith(ABOVE_THE_FORCES))
                 for module, targets in graph.items() if module.startswith("openmm_kernelbd.forces")}
    assert not {m: t for m, t in offending.items() if t}


def test_the_cycle_finder_sees_a_lazy_import(tmp_path):
    """The two halves of the check on a made-up package: a function-level import is an edge,
    and a three-module loop is reported."""
    source = tmp_path / "lower.py"
    source.write_text("import math\n\ndef late():\n    from .upper import thing\n    return thing\n")
    known = {"openmm_kernelbd.lower", "openmm_kernelbd.upper"}
    assert imported_modules("openmm_kernelbd.lower", source, known) == {"openmm_kernelbd.upper"}
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert find_cycles(graph) == [["a", "b", "c"]]
    assert find_cycles({"a": {"b"}, "b": set()}) == []
