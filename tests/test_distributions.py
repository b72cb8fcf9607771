"""The estimators' chi^2 and F functions (scipy.special) give scipy.stats' values exactly."""

from __future__ import annotations

import numpy as np
from scipy import stats

from calib.estimate.distributions import chi2_cdf, chi2_ppf, chi2_sf, f_ppf


def test_chi2_and_f_match_scipy_stats():
    x = np.array([0.0, 0.3, 3.0, 9.0, 25.0, 400.0, np.inf])
    for df in (1, 2.5, 3, 5, 40):
        assert np.array_equal(chi2_cdf(x, df), stats.chi2.cdf(x, df))
        assert np.array_equal(chi2_sf(x, df), stats.chi2.sf(x, df))
    q = np.array([0.01, 0.5, 0.99, 0.999])
    for df in (1, 2, 7, 30):
        assert np.array_equal(chi2_ppf(q, df), stats.chi2.ppf(q, df))
    dfn, dfd = np.array([1.0, 3.0, 100.0]), np.array([10.0, 1.0, 5000.0])
    assert np.array_equal(f_ppf(0.99, dfn, dfd), stats.f.ppf(0.99, dfn, dfd))
