"""tools/mutate.py (make mutate, not in CI) stays in step with the code it mutates: every function
it names exists, and every equivalent mutant it lists names a line that still exists. A refactor
that moves a law into a new function (as the lane kernels did) or rewrites a listed line fails
here instead of silently shrinking the mutation run or turning ties into survivors."""

from __future__ import annotations

import ast
import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _mutate():
    spec = importlib.util.spec_from_file_location("fjr_tools_mutate", REPO / "tools" / "mutate.py")
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_targets_name_existing_functions_and_test_files():
    mutate = _mutate()
    assert {t.name for t in mutate.TARGETS} >= {"control laws", "fuzzy system", "plant derivative", "E2E check",
                                                 "codec", "PSO operators", "GA operators"}
    for t in mutate.TARGETS:
        tree = ast.parse((REPO / t.path).read_text())
        defined = {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
        missing = set(t.functions) - defined
        assert not missing, f"{t.name}: {t.path} has no {sorted(missing)}"
        for arg in t.tests:
            if arg.startswith("tests/"):
                assert (REPO / arg).is_file(), f"{t.name}: {arg}"


def test_equivalent_mutants_name_existing_lines():
    mutate = _mutate()
    for key, reason in mutate.EQUIVALENT.items():
        path, line = key[0], key[1]
        lines = {s.strip() for s in (REPO / path).read_text().splitlines()}
        assert line in lines, f"EQUIVALENT names a line {path} no longer has: {line!r}"
        assert reason


def test_functions_called_by_a_mutated_function_are_mutated_too():
    """A listed function's callees in the same module are listed too (the wrapper -> kernel
    chain: controller_step -> controller_step_inplace -> controller_step_lanes -> _afc_lanes)."""
    mutate = _mutate()
    for t in mutate.TARGETS:
        if not t.functions:
            continue  # the whole module
        tree = ast.parse((REPO / t.path).read_text())
        defs = {n.name: n for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
        for name in t.functions:
            called = {c.func.id for c in ast.walk(defs[name]) if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)}
            unlisted = (called & set(defs)) - set(t.functions) - {n.name for n in ast.walk(defs[name])
                                                                 if isinstance(n, ast.FunctionDef) and n is not defs[name]}
            assert not unlisted, f"{t.name}: {name} calls {sorted(unlisted)}, which the run does not mutate"
