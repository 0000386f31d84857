"""The robot emulator: plant model, drive and sensor models, and the fjr-emulator process."""

from .numba_cache import configure as _configure_numba_cache

NUMBA_CACHE_DIR = _configure_numba_cache()
