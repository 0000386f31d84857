"""One numba cache directory per version of the source.

numba re-validates a cached kernel only against the file that defines it, not against
the files of the functions it calls (and inlines): after an edit of
``plant_emulator/dynamics.py`` the cached closed loop in ``fjr_rt/sim.py`` would keep
running the old plant. Keying the cache directory by a digest of every source file of
both packages makes any edit start a fresh cache, while unchanged sources (a new clone
of the same commit, another process) reuse it.

Location: ``$FJR_NUMBA_CACHE`` (default ``~/.cache/fjr/numba``) / <digest>; a
``NUMBA_CACHE_DIR`` set in the environment is used as the root instead.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGES = ("plant_emulator", "fjr_rt")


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
    """Point numba's cache at the directory of this source version; returns it."""
    import numba

    base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("FJR_NUMBA_CACHE") \
        or str(Path.home() / ".cache" / "fjr" / "numba")
    directory = os.path.join(base, source_digest())
    numba.config.CACHE_DIR = directory
    return directory
