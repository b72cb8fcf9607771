"""Entry point of ``omnical``: builds the parser from the subcommand modules and maps errors.

Exit codes (CONVENTIONS section 4): 0 success, 1 the estimate is unreliable, 2 bad input, 130
interrupted (Ctrl-C), 143 terminated (SIGTERM), 70 an internal error. Errors are one line on
stderr (``omnical: error: ...``), never a traceback; set ``OMNICAL_DEBUG=1`` to see the
traceback of an unexpected internal error. A command given ``--json`` also prints
``{"error": MESSAGE, "exit": CODE}`` on stdout when it fails, so that a script reading stdout
gets the reason.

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
interrupt. SIGTERM is handled the same way (:class:`Terminated`, a ``KeyboardInterrupt``, so
every output transaction removes what it staged) and answered ``omnical: terminated`` with exit
code 143. This module imports only light modules at its top and :mod:`importlib.metadata`
inside :func:`build_parser`. An interrupt that lands before :func:`main` runs, in the Python
interpreter's own start-up (its ``site`` import), is a fatal error of the interpreter that no
program can catch.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import json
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


#: Exit codes of an interrupt (SIGINT) and of a termination request (SIGTERM: 128 + 15).
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like ``KeyboardInterrupt`` (whose cleanup it gets)."""


class _UsageError(SystemExit):
    """A usage error of the parser (exit code 2) that keeps its one-line message."""

    def __init__(self, message: str) -> None:
        super().__init__(2)
        self.message = message


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        line = _one_line(f"{self.prog}: error: {message} (see --help)")
        sys.stderr.write(line + "\n")
        raise _UsageError(line)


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
    """SIGINT and SIGTERM handlers that raise ``KeyboardInterrupt`` (SIGTERM: its subclass
    :class:`Terminated`) as Python's SIGINT handler does and remember which fired;
    :meth:`restore` puts the previous handlers back (for callers of :func:`main`)."""

    def __init__(self) -> None:
        self.fired: int | None = None
        self._previous: dict[int, Any] = {}
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(ValueError):  # signal.signal works in the main thread only
                self._previous[sig] = signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        self.fired = signum
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    def restore(self, *, exiting: bool) -> None:
        """Put the previous handlers back, or with ``exiting`` (the program's own run, about
        to exit) ignore further signals, so that one after the work is done is silent."""
        for sig, previous in self._previous.items():
            if previous is not None:
                with contextlib.suppress(ValueError, TypeError):
                    signal.signal(sig, signal.SIG_IGN if exiting else previous)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``omnical`` with ``argv`` (default ``sys.argv[1:]``); return the exit code.

    Usage errors, ``--help`` and ``--version`` raise :class:`SystemExit` (with code 2 or 0),
    as :mod:`argparse` does; everything else returns its code, an interrupt 130, SIGTERM 143.
    Called with ``argv=None`` (the ``omnical`` program) it leaves SIGINT and SIGTERM ignored
    when it returns, as the process is about to exit; otherwise it restores the caller's
    handlers.
    """
    watch = _InterruptWatch()
    words = list(sys.argv[1:] if argv is None else argv)
    wants_json = "--json" in words[: words.index("--")] if "--" in words else "--json" in words
    try:
        return _main(argv, watch, wants_json)
    except KeyboardInterrupt as exc:
        return _interrupted(isinstance(exc, Terminated), wants_json)
    except _UsageError as exc:
        _json_error(wants_json, exc.message, 2)
        raise
    finally:
        watch.restore(exiting=argv is None)


def _main(argv: Sequence[str] | None, watch: _InterruptWatch, wants_json: bool) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help(sys.stderr)
            return 2
        wants_json = bool(getattr(args, "json", False))
        with warnings.catch_warnings():
            _show_data_warnings(quiet=bool(getattr(args, "quiet", False)))
            return int(args.func(args) or 0)
    except Exception as exc:
        if watch.fired is not None:  # an interrupt that a library turned into another error
            return _interrupted(watch.fired == signal.SIGTERM, wants_json)
        message, code = _report(exc)
        _json_error(wants_json, message, code)
        return code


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


def _report(exc: Exception) -> tuple[str, int]:
    """Print the one line of an error; return that line and the exit code."""
    if isinstance(exc, OmnicalError):
        return _error(str(exc)), exc.exit_code
    if isinstance(exc, OSError):
        name = f" {exc.filename}:" if getattr(exc, "filename", None) else ""
        return _error(f"{name} {exc.strerror or exc}".strip()), 2
    if isinstance(exc, MemoryError):
        return _error("not enough memory for this input (try a shorter log or a smaller "
                      "setting)"), 2
    if isinstance(exc, UnicodeError):
        # A path or name with bytes that are not UTF-8 (held as surrogates) that a file or
        # stream cannot take.
        return _error(f"a path or name holds bytes that are not UTF-8{_bad_text(exc)}: "
                      "rename it, or give it through a UTF-8 path"), 2
    # An internal bug: one line unless debugging is asked for.
    if os.environ.get("OMNICAL_DEBUG"):
        raise exc
    line = _one_line(f"omnical: internal error: {type(exc).__name__}: {exc} (OMNICAL_DEBUG=1 "
                     "for details)")
    sys.stderr.write(line + "\n")
    return line, 70


def _bad_text(exc: UnicodeError) -> str:
    """`` (WORD)``: the word of a Unicode error's text that holds the bad character, shown
    with escapes; empty if the error does not say."""
    obj, start = getattr(exc, "object", None), getattr(exc, "start", None)
    if not isinstance(obj, str) or not isinstance(start, int):
        return ""
    left = max(obj.rfind(c, 0, start) for c in " \n\t'\"") + 1
    ends = [i for i in (obj.find(c, start) for c in " \n\t'\"") if i >= 0]
    word = obj[left:min(ends) if ends else len(obj)]
    shown = word.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")
    return f" ({shown[:200]})"


def _json_error(wanted: bool, line: str, code: int) -> None:
    """With ``--json``, the error as ``{"error": ..., "exit": ...}`` on stdout."""
    if not wanted:
        return
    message = line.split(": error: ", 1)[-1] if ": error: " in line else line
    with contextlib.suppress(OSError, ValueError):
        sys.stdout.write(json.dumps({"error": message, "exit": code}) + "\n")
        sys.stdout.flush()


def _one_line(text: str) -> str:
    """``text`` on one line, at most :data:`MAX_MESSAGE` characters."""
    flat = " ".join(text.split())
    return flat if len(flat) <= MAX_MESSAGE else flat[: MAX_MESSAGE - 3] + "..."


def _error(message: str) -> str:
    line = _one_line(f"omnical: error: {message}")
    sys.stderr.write(line + "\n")
    return line


def _interrupted(terminated: bool = False, wants_json: bool = False) -> int:
    """Report an interrupt (SIGTERM with ``terminated``); a second signal while doing so is
    ignored."""
    previous: dict[int, Any] = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(ValueError):  # signal.signal only works in the main thread
            previous[sig] = signal.signal(sig, signal.SIG_IGN)
    word, code = ("terminated", EXIT_TERMINATED) if terminated else ("interrupted",
                                                                     EXIT_INTERRUPTED)
    sys.stderr.write(f"omnical: {word}\n")
    _json_error(wants_json, word, code)
    for signum, handler in previous.items():
        if handler is not None:
            signal.signal(signum, handler)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
