"""Entry point of ``omnical``: builds the parser from the subcommand modules and maps errors.

Exit codes (CONVENTIONS section 4): 0 success, 1 the estimate is unreliable, 2 bad input. Errors
are one line on stderr (``omnical: error: ...``), never a traceback; set ``OMNICAL_DEBUG=1`` to
see the traceback of an unexpected internal error.

Subcommands register themselves through ``register(subparsers)`` functions: those of ``calib``
are listed here, others (the simulator's ``simulate`` and ``power``) come through the
``omnical.commands`` entry-point group, so ``calib`` never imports ``sim``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Callable, Sequence
from importlib.metadata import entry_points

from calib import __version__
from calib.errors import OmnicalError

#: calib's own subcommand modules, each with ``register(subparsers)``.
_CALIB_COMMANDS = ("info", "convert", "calibrate", "evaluate", "export")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (see --help)\n")
        raise SystemExit(2)


def build_parser() -> argparse.ArgumentParser:
    """The full ``omnical`` parser with every available subcommand."""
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
        except (ImportError, AttributeError):
            continue  # a plug-in that is not installed (or not built yet) adds nothing
        register(sub)
        registered.add(ep.name)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``omnical`` with ``argv`` (default ``sys.argv[1:]``); return the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        code = args.func(args)
        return int(code or 0)
    except OmnicalError as exc:
        sys.stderr.write(f"omnical: error: {exc}\n")
        return exc.exit_code
    except OSError as exc:
        name = f" {exc.filename}" if getattr(exc, "filename", None) else ""
        sys.stderr.write(f"omnical: error:{name} {exc.strerror or exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("omnical: interrupted\n")
        return 130
    except Exception as exc:  # an internal bug: one line unless debugging is asked for
        if os.environ.get("OMNICAL_DEBUG"):
            raise
        sys.stderr.write(
            f"omnical: internal error: {type(exc).__name__}: {exc} (OMNICAL_DEBUG=1 for details)\n"
        )
        return 70


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
