"""Front-door plumbing of every CLI (fjr_rt.cli and the HIL process front in fjr_rt.runtime):
one-line errors (exit 2 for configuration and usage, 1 for an internal error with the
traceback written into the run directory), range-checked flags and the ``--out`` check made
before any work."""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
import traceback
from pathlib import Path
from collections.abc import Callable

from .config import ConfigError
from .validate import Range

EXIT_CONFIG = 2
EXIT_INTERNAL = 1
TRACEBACK_FILE = "traceback.txt"


class Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (``prog: error: argument --x: ...``, exit 2)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        self.exit(EXIT_CONFIG, f"{self.prog}: error: {message} (see --help)\n")


def ranged(text: str, integer: bool = False, what: str = ""):
    """argparse type: a finite number (or integer) inside the interval ``text``."""
    rng = Range.parse(text)

    def parse(arg: str):
        try:
            v = int(arg) if integer else float(arg)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected {'an integer' if integer else 'a number'}, got {arg!r}") from None
        if not math.isfinite(v) or not rng.contains(v):
            raise argparse.ArgumentTypeError(f"must be in {rng.text}, got {arg}")
        return v

    parse.__name__ = what or ("integer" if integer else "number")
    return parse


def check_out_dir(path: str | Path, flag: str = "--out") -> Path:
    """Refuse, before any work, an output directory that cannot be created or written: an
    existing file, a path under a file, a read-only or pseudo file system (``/proc/x``).
    Nothing is left behind: the probe directory or file is removed again."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{flag} {out}: exists and is not a directory")
    probe_in = out
    while not probe_in.exists():
        if probe_in.parent == probe_in:
            break
        probe_in = probe_in.parent
    if not probe_in.is_dir():
        raise ConfigError(f"{flag} {out}: {probe_in} is not a directory")
    try:  # a real probe: access() says yes to root on /proc and read-only mounts
        probe = tempfile.mkdtemp(prefix=".fjr-probe-", dir=probe_in)
        try:
            with open(os.path.join(probe, "w"), "w") as f:
                f.write("x")
        finally:
            for name in ("w",):
                try:
                    os.unlink(os.path.join(probe, name))
                except OSError:
                    pass
            os.rmdir(probe)
    except OSError as exc:
        raise ConfigError(f"{flag} {out}: cannot create or write a directory in {probe_in} "
                          f"({exc.strerror or exc})") from None
    return out


def write_traceback(prog: str, out: Path | None) -> Path:
    """The current exception's full traceback, in ``out`` (the run directory) if it can be
    written there, else in the temporary directory; returns the file."""
    text = f"{prog} {time.strftime('%Y-%m-%d %H:%M:%S')} argv {sys.argv}\n" + traceback.format_exc()
    if out is not None:
        try:
            out.mkdir(parents=True, exist_ok=True)
            path = out / TRACEBACK_FILE
            path.write_text(text)
            return path
        except OSError:
            pass
    fd, name = tempfile.mkstemp(prefix=f"{prog}-traceback-", suffix=".txt")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return Path(name)


def internal_error(prog: str, exc: BaseException, out: Path | None) -> int:
    """One line: an internal error, and where its traceback is; exit status 1."""
    where = write_traceback(prog, out)
    msg = str(exc).splitlines()[0] if str(exc) else ""
    print(f"{prog}: internal error (a bug, please report it): {type(exc).__name__}"
          f"{': ' + msg if msg else ''}; full traceback in {where}", file=sys.stderr)
    return EXIT_INTERNAL


def run_cli(prog: str, body: Callable[[], int], out: Callable[[], Path | None] | None = None) -> int:
    """Run ``body``; a ConfigError becomes one line on stderr, exit 2; any other exception is
    an internal error: one line, traceback in the run directory ``out()``, exit 1."""
    try:
        return body()
    except ConfigError as exc:
        print(f"{prog}: config error: {exc}", file=sys.stderr)
        return EXIT_CONFIG
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: stop quietly, like any Unix tool
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        where = None
        if out is not None:
            try:
                where = out()
            except Exception:  # noqa: BLE001
                where = None
        return internal_error(prog, exc, where)
