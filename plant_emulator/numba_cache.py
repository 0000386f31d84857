"""One numba cache directory per version of the source, and the decorator that uses it.

numba re-validates a cached kernel only against the file that defines it, not against
the files of the functions it calls (and inlines): after an edit of
``plant_emulator/dynamics.py`` the cached closed loop in ``fjr_rt/sim.py`` would keep
running the old plant. Keying the cache directory by a digest of every source file of
both packages makes any edit start a fresh cache, while unchanged sources (a new clone
of the same commit, another process) reuse it.

Every compiled kernel of both packages is declared with :func:`cached_njit`, which points
numba's cache at that directory before the kernel is created (numba picks a kernel's
cache location when the decorator runs). Nothing needs to be imported first for it.

Location: ``$FJR_NUMBA_CACHE`` (default ``~/.cache/fjr/numba``) / <digest>; a
``NUMBA_CACHE_DIR`` set in the environment is used as the root instead.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numba

_PACKAGES = ("plant_emulator", "fjr_rt")
_directory: str | None = None


def source_digest() -> str:
    """SHA-256 (16 hex digits) over the relative path and bytes of every .py file."""
    root = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            h.update(str(path.relative_to(root)).encode())
            h.update(path.read_bytes())
    return h.hexdigest()[:16]


def configure() -> str:
    """Point numba's cache at the directory of this source version (once); returns it."""
    global _directory
    if _directory is None:
        base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("FJR_NUMBA_CACHE") \
            or str(Path.home() / ".cache" / "fjr" / "numba")
        _directory = os.path.join(base, source_digest())
        numba.config.CACHE_DIR = _directory  # type: ignore[attr-defined]
    return _directory


def cache_dir() -> str:
    """The cache directory of this source version (configured on first use)."""
    return configure()


def cached_njit(*args: Any, **options: Any) -> Any:
    """``numba.njit(..., cache=True)`` into :func:`cache_dir`; bare (``@cached_njit``) or with
    options (``@cached_njit(parallel=True)``)."""
    configure()
    return numba.njit(*args, cache=True, **options)  # type: ignore[call-overload]
