"""Shared fixtures for the test suite. Keep this file small: one fixture per shared need."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository checkout (configs/, benchmarks/, ...)."""
    return REPO


@pytest.fixture(scope="session")
def nominal_plant():
    """The nominal plant of docs/model.md §1 (built-in defaults)."""
    from plant_emulator.params import PlantParams

    return PlantParams()


@pytest.fixture(scope="session")
def console_script():
    """Path of an installed console script next to the running interpreter (e.g. ``fjr-sim``)."""
    import sys

    def find(name: str) -> str:
        path = Path(sys.executable).parent / name
        if not path.exists():
            pytest.fail(f"console script {name} is not installed in {path.parent}: "
                        "install the project first (make test does)")
        return str(path)

    return find


@pytest.fixture()
def subprocess_env() -> dict:
    """Environment for running the project's console scripts as subprocesses."""
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    env.pop("PYTHONWARNINGS", None)
    return env
