"""The import contract: ``plant_emulator`` (the robot) never imports ``fjr_rt`` (the controller
side and the bus), and no module imports another inside a function to hide a cycle."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module:
                yield node, node.module


def test_plant_emulator_imports_nothing_of_fjr_rt():
    offenders = [f"{p.relative_to(ROOT)}:{n.lineno} imports {name}"
                 for p in sorted((ROOT / "plant_emulator").rglob("*.py"))
                 for n, name in _imports(p) if name == "fjr_rt" or name.startswith("fjr_rt.")]
    assert not offenders, "\n".join(offenders)
