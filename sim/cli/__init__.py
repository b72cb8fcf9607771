"""The simulator's ``omnical`` subcommands, one thin module each, as in :mod:`calib.cli`.

:mod:`sim.cli.simulate` (``omnical simulate``) and :mod:`sim.cli.power` (``omnical power``) each
have a ``register(subparsers)`` that ``omnical`` finds through the ``omnical.commands`` entry
points (``pyproject.toml``), so :mod:`calib` never imports :mod:`sim`.
"""
