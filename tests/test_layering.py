"""The import contract (README, Layout):

* ``plant_emulator`` (the robot) never imports ``fjr_rt`` (the controller side and the bus);
* the module import graph of both packages has no cycle, counting the imports made inside
  functions too, so a function-local import cannot stand in for a cycle;
* the layers import downwards only: the robot, then the control and protocol core, then the
  runtime (bus nodes), then the applications (tuning, comparison, HIL harness, reliability),
  then the command-line fronts;
* importing ``fjr_rt`` has no side effect on other packages (no hidden import of plant_emulator).

Third-party lazy imports (matplotlib, dask, ...) are outside the graph and fine."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("plant_emulator", "fjr_rt")

#: layer of each module, by longest matching prefix; a module may import its own layer and below
LAYERS = {
    "plant_emulator": 0,
    "fjr_rt": 1,  # the control law, kinds, config, simulation, protocol, metrics, files
    "fjr_rt.runtime": 2,  # the bus nodes and their process front
    "fjr_rt.faults": 2,
    "fjr_rt.tuning": 3,
    "fjr_rt.compare": 3,
    "fjr_rt.figures": 3,
    "fjr_rt.verify": 3,
    "fjr_rt.pair": 3,
    "fjr_rt.hil": 3,
    "fjr_rt.reliability": 4,
    "fjr_rt.cli": 5,
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def _imports(path: Path, name: str, modules: dict[str, Path]):
    """(line, imported internal module, inside a function?) for every import in the file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    is_pkg = path.name == "__init__.py"
    local: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            local |= {id(n) for n in ast.walk(node) if n is not node}
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [f"{mod}.{a.name}" if f"{mod}.{a.name}" in modules else mod for a in node.names]
        for t in targets:
            while t and t not in modules:  # import a.b.c of a module a.b.c, or a name of a.b
                t = t.rpartition(".")[0]
            if t and t != name:
                yield node.lineno, t, id(node) in local


def _graph():
    modules = _modules()
    return modules, {m: list(_imports(p, m, modules)) for m, p in modules.items()}


def _layer(module: str) -> int:
    best = max((k for k in LAYERS if module == k or module.startswith(k + ".")), key=len)
    return LAYERS[best]


def test_plant_emulator_imports_nothing_of_fjr_rt():
    modules, graph = _graph()
    offenders = [f"{modules[m].relative_to(ROOT)}:{line} imports {t}"
                 for m, edges in graph.items() if m.startswith("plant_emulator")
                 for line, t, _ in edges if t.startswith("fjr_rt")]
    assert not offenders, "\n".join(offenders)


def test_no_import_cycle_even_through_function_local_imports():
    """Tarjan's strongly connected components over every import (top level and local)."""
    modules, graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for _, w, _ in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in graph:
        if v not in index:
            visit(v)
    detail = []
    for comp in cycles:
        members = set(comp)
        detail.append(" <-> ".join(comp) + ": " + "; ".join(
            f"{m}:{line} imports {t}{' (inside a function)' if loc else ''}"
            for m in comp for line, t, loc in graph[m] if t in members))
    assert not cycles, "import cycles:\n" + "\n".join(detail)


def test_layers_import_downwards_only():
    modules, graph = _graph()
    offenders = [f"{modules[m].relative_to(ROOT)}:{line} ({_layer(m)}) imports {t} ({_layer(t)})"
                 for m, edges in graph.items() for line, t, _ in edges if _layer(t) > _layer(m)]
    assert not offenders, "upward imports:\n" + "\n".join(offenders)


def test_importing_fjr_rt_has_no_side_effect_import():
    code = "import sys, fjr_rt; print(sorted(m for m in sys.modules if m.startswith(('plant_emulator', 'numba'))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout
