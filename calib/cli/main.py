"""Entry point of ``omnical``: builds the parser from the subcommand modules and maps errors.

Exit codes (CONVENTIONS section 4): 0 success, 1 the estimate is unreliable, 2 bad input, 130
interrupted (Ctrl-C), 70 an internal error. Errors are one line on stderr
(``omnical: error: ...``), never a traceback; set ``OMNICAL_DEBUG=1`` to see the traceback of
an unexpected internal error.

Subcommands register themselves through ``register(subparsers)`` functions: those of ``calib``
are listed here, others (the simulator's ``simulate`` and ``power``) come through the
``omnical.commands`` entry-point group, so ``calib`` never imports ``sim``.

Start-up: the subcommand modules and plug-ins import only light modules when they register (no
estimator, log reader, filter or plotting back end; their ``run`` functions import those, and
defaults the estimators define are read through :func:`calib.cli.common.deferred_argument` when
that subcommand is parsed), so that ``omnical --help`` and ``omnical info`` start quickly
(``benchmarks/bench_startup.py``; ``tests/test_startup.py`` checks the imports).

Interrupts: :func:`main` installs its own SIGINT handler first, then catches
``KeyboardInterrupt`` around everything it does, including the imports of the subcommand modules
and the plug-in loading, and answers
``omnical: interrupted`` with exit code 130. The handler also records that an interrupt came:
an extension module whose import is interrupted raises ``ImportError: initialization failed``
instead (pybind11 modules such as gtsam do), and any error after an interrupt is reported as the
interrupt. This module imports only light modules at its top and :mod:`importlib.metadata`
inside :func:`build_parser`. An interrupt that lands before :func:`main` runs, in the Python
interpreter's own start-up (its ``site`` import), is a fatal error of the interpreter that no
program can catch.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import signal
import sys
import warnings
from collections.abc import Callable, Sequence
from types import FrameType
from typing import Any, TextIO

from calib import __version__
from calib.errors import OmnicalError

#: calib's own subcommand modules, each with ``register(subparsers)``.
_CALIB_COMMANDS = ("info", "convert", "calibrate", "evaluate", "export", "odom", "robot")

#: Longest error message printed (characters); longer ones are cut.
MAX_MESSAGE = 1000


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(_one_line(f"{self.prog}: error: {message} (see --help)") + "\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The full ``omnical`` parser with every available subcommand."""
    # Imported here, inside main()'s interrupt handling: it costs a good part of the start-up.
    from importlib.metadata import entry_points

    parser = _Parser(prog="omnical", description="Odometry calibration for omni-wheel robots.")
    parser.add_argument("--version", action="version", version=f"omnical {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    registered: set[str] = set()
    for name in _CALIB_COMMANDS:
        try:
            mod = importlib.import_module(f"calib.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"calib.cli.{name}":
                raise
            continue
        mod.register(sub)
        registered.add(name)
    for ep in sorted(entry_points(group="omnical.commands"), key=lambda e: e.name):
        if ep.name in registered:
            continue
        try:
            register: Callable[[argparse._SubParsersAction], None] = ep.load()
        except ModuleNotFoundError as exc:
            # A plug-in whose package is not installed adds nothing; an import error inside
            # an installed plug-in is a bug and surfaces as one.
            if exc.name is None or not ep.module.startswith(exc.name):
                raise
            continue
        register(sub)
        registered.add(ep.name)
    return parser


class _InterruptWatch:
    """A SIGINT handler that raises ``KeyboardInterrupt`` as Python's does and remembers that it
    fired; :meth:`restore` puts the previous handler back (for callers of :func:`main`)."""

    def __init__(self) -> None:
        self.fired = False
        self._previous: Any = None
        with contextlib.suppress(ValueError):  # signal.signal works in the main thread only
            self._previous = signal.signal(signal.SIGINT, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.fired = True
        raise KeyboardInterrupt

    def restore(self, *, exiting: bool) -> None:
        """Put the previous handler back, or with ``exiting`` (the program's own run, about
        to exit) ignore further interrupts, so that one after the work is done is silent."""
        if self._previous is not None:
            with contextlib.suppress(ValueError, TypeError):
                signal.signal(signal.SIGINT, signal.SIG_IGN if exiting else self._previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``omnical`` with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Usage errors, ``--help`` and ``--version`` raise :class:`SystemExit` (with code 2 or 0),
    as :mod:`argparse` does; everything else returns its code, an interrupt 130. Called with
    ``argv=None`` (the ``omnical`` program) it leaves SIGINT ignored when it returns, as the
    process is about to exit; otherwise it restores the caller's handler.
    """
    watch = _InterruptWatch()
    try:
        return _main(argv, watch)
    except KeyboardInterrupt:
        return _interrupted()
    finally:
        watch.restore(exiting=argv is None)


def _main(argv: Sequence[str] | None, watch: _InterruptWatch) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        with warnings.catch_warnings():
            _show_data_warnings(quiet=bool(getattr(args, "quiet", False)))
            return int(args.func(args) or 0)
    except Exception as exc:
        if watch.fired:  # an interrupt that a library turned into another error
            return _interrupted()
        return _report(exc)


def _show_data_warnings(*, quiet: bool) -> None:
    """Print each :class:`calib.plausibility.DataWarning` (a gap that split a run, ...) as one
    line ``omnical: warning: ...`` on stderr, unless ``quiet``; other warnings as before.

    Call inside :func:`warnings.catch_warnings`, which restores the previous behaviour.
    """
    # Imported here, after the subcommands (which import it anyway), as build_parser does.
    data_warning = importlib.import_module("calib.plausibility").DataWarning
    previous = warnings.showwarning

    def show(message: Warning | str, category: type[Warning], filename: str, lineno: int,
             file: TextIO | None = None, line: str | None = None) -> None:
        if not issubclass(category, data_warning):
            previous(message, category, filename, lineno, file, line)
        elif not quiet:
            sys.stderr.write(_one_line(f"omnical: warning: {message}") + "\n")

    warnings.simplefilter("always", data_warning)
    warnings.showwarning = show


def _report(exc: Exception) -> int:
    """Print the one line of an error and return its exit code."""
    if isinstance(exc, OmnicalError):
        _error(str(exc))
        return exc.exit_code
    if isinstance(exc, OSError):
        name = f" {exc.filename}:" if getattr(exc, "filename", None) else ""
        _error(f"{name} {exc.strerror or exc}".strip())
        return 2
    if isinstance(exc, MemoryError):
        _error("not enough memory for this input (try a shorter log or a smaller setting)")
        return 2
    # An internal bug: one line unless debugging is asked for.
    if os.environ.get("OMNICAL_DEBUG"):
        raise exc
    sys.stderr.write(_one_line(
        f"omnical: internal error: {type(exc).__name__}: {exc} (OMNICAL_DEBUG=1 for "
        "details)") + "\n")
    return 70


def _one_line(text: str) -> str:
    """``text`` on one line, at most :data:`MAX_MESSAGE` characters."""
    flat = " ".join(text.split())
    return flat if len(flat) <= MAX_MESSAGE else flat[: MAX_MESSAGE - 3] + "..."


def _error(message: str) -> None:
    sys.stderr.write(_one_line(f"omnical: error: {message}") + "\n")


def _interrupted() -> int:
    """Report an interrupt; a second Ctrl-C while doing so is ignored."""
    previous = None
    with contextlib.suppress(ValueError):  # signal.signal only works in the main thread
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.stderr.write("omnical: interrupted\n")
    if previous is not None:
        signal.signal(signal.SIGINT, previous)
    return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
