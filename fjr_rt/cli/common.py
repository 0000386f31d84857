"""Shared CLI plumbing: one-line errors with exit status 2."""

from __future__ import annotations

import sys
from collections.abc import Callable

from ..config import ConfigError

EXIT_CONFIG = 2


def run_cli(prog: str, body: Callable[[], int]) -> int:
    """Run ``body``; a ConfigError (or ValueError from bad input) becomes one line on stderr, exit 2."""
    try:
        return body()
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly, like any Unix tool
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
