"""The ``omnical`` command line: one thin module per subcommand, each a plain function.

Every subcommand module (:mod:`~calib.cli.info`, :mod:`~calib.cli.convert`,
:mod:`~calib.cli.calibrate`, :mod:`~calib.cli.evaluate`) has ``register(subparsers)`` and
``run(args)``; the pieces they share live in :mod:`calib.cli.common`, and no subcommand module
imports another. :mod:`calib.cli.main` builds the parser and maps errors to exit codes.
"""
