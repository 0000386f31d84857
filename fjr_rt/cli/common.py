"""Shared CLI plumbing (defined in :mod:`fjr_rt.front`, a core module the HIL process front
in fjr_rt.runtime can use too)."""

from ..front import (  # noqa: F401 - re-exported for the CLIs
    EXIT_CONFIG, EXIT_INTERNAL, TRACEBACK_FILE, Parser, check_out_dir, internal_error, ranged, run_cli,
    write_traceback,
)
