"""The chi^2 and F distribution functions the estimators use, from :mod:`scipy.special`.

``scipy.stats`` costs about 0.4 s of CPU to import (it builds the docstrings of every
distribution), most of what a calibration's variance components now take; these are the
functions ``scipy.stats.chi2`` and ``scipy.stats.f`` call for arguments inside their support
(the same special functions, so the same values).
"""

from __future__ import annotations

from numpy.typing import ArrayLike
from scipy import special

from calib.types import Array

__all__ = ["chi2_cdf", "chi2_ppf", "chi2_sf", "f_ppf"]


def chi2_cdf(x: ArrayLike, df: ArrayLike) -> Array:
    """``P(chi^2_df <= x)``, as ``scipy.stats.chi2.cdf`` for ``x >= 0``, ``df > 0``."""
    return special.chdtr(df, x)


def chi2_sf(x: ArrayLike, df: ArrayLike) -> Array:
    """``P(chi^2_df > x)``, as ``scipy.stats.chi2.sf`` for ``x >= 0``, ``df > 0``."""
    return special.chdtrc(df, x)


def chi2_ppf(q: ArrayLike, df: ArrayLike) -> Array:
    """The ``q`` quantile of ``chi^2_df``, as ``scipy.stats.chi2.ppf`` for ``0 < q < 1``."""
    return 2.0 * special.gammaincinv(0.5 * df, q)  # type: ignore[operator]


def f_ppf(q: ArrayLike, dfn: ArrayLike, dfd: ArrayLike) -> Array:
    """The ``q`` quantile of ``F(dfn, dfd)``, as ``scipy.stats.f.ppf`` for ``0 < q < 1``."""
    return special.fdtri(dfn, dfd, q)
