"""Packages whose public names are imported on first use (PEP 562).

A package ``__init__`` that re-exports names of its modules imports those modules when it is
imported; :func:`lazy_exports` defers each import to the first use of one of its names, so that
importing one light module of the package (``calib.odometry.track``, ``sim.cli.simulate``) does
not load the heavy ones (the filter and filterpy, the sensor models and ``calib.io``).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(package: str, home: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``__getattr__`` and ``__dir__`` for ``package``, whose name ``n`` lives in the module
    ``package.home[n]``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    home : mapping of str to str
        Public name -> submodule (relative to ``package``).

    Returns
    -------
    getattr, dir : callable
        Assign them to the package's ``__getattr__`` and ``__dir__`` (its ``__all__`` and the
        lazy names). A name is imported once and kept in the package's namespace; an unknown
        one raises ``AttributeError``.
    """

    def getattr_(name: str) -> Any:
        module = home.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        vars(sys.modules[package])[name] = value
        return value

    def dir_() -> list[str]:
        return sorted(set(vars(sys.modules[package]).get("__all__", ())) | set(home))

    return getattr_, dir_
