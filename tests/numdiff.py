"""Central differences for the Jacobian tests: one helper for every module that checks one."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from calib import se2


def numdiff(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float = 1e-6,
            wrap: Sequence[int] = ()) -> np.ndarray:
    """Central differences of ``f`` at ``x``, shape ``f(x).shape + (x.size,)``.

    Parameters
    ----------
    f : callable
        A function of a 1-D array.
    x : ndarray, shape (P,)
    h : float
        Step of every coordinate.
    wrap : sequence of int
        Entries of a 1-D ``f`` that are angles: their differences are wrapped to (-pi, pi].
    """
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = h
        d = np.array(f(x + e) - f(x - e), dtype=float)
        for i in wrap:
            d[i] = se2.wrap_angle(d[i])
        cols.append(d / (2 * h))
    return np.stack(cols, axis=-1)
