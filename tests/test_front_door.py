"""The repository is self-contained: nothing points outside it (the old ../shared contract),
and every relative link of the README and docs/ names a file that exists."""
from __future__ import annotations

import re
import subprocess

import pytest


def _tracked(repo_root) -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files"], cwd=repo_root, capture_output=True, text=True,
                             check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.fail("git ls-files failed: the front-door test needs a git checkout")
    return [f for f in out if f.endswith((".py", ".md", ".yaml", ".toml", ".sh", ".txt", ".cfg"))
            or f == "Makefile"]


def test_nothing_points_outside_the_repository(repo_root):
    pattern = re.compile(r"\.\./shared|shared/spec|SYSTEM\.md")
    me = "tests/test_front_door.py"
    hits = [f"{f}:{i}" for f in _tracked(repo_root) if f != me
            for i, line in enumerate((repo_root / f).read_text(errors="replace").splitlines(), 1)
            if pattern.search(line)]
    assert hits == []


def test_the_contract_is_in_the_repository(repo_root):
    text = (repo_root / "docs" / "model.md").read_text()
    for section in ("§1 Plant", "§2 What the controller measures", "§3 Controller", "§4 Reference",
                    "§5 Tuning", "§6 Simulation cases", "§7 Hardware in the loop"):
        assert f"## {section}" in text


def test_relative_links_resolve(repo_root):
    link = re.compile(r"\]\(([^)#\s]+)(?:#[^)]*)?\)")
    missing = []
    for md in [repo_root / "README.md", *sorted((repo_root / "docs").glob("*.md"))]:
        for target in link.findall(md.read_text()):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (md.parent / target).exists():
                missing.append(f"{md.relative_to(repo_root)} -> {target}")
    assert missing == []
