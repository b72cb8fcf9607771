"""Batched algebra of many small blocks: SPD inverses, sums over windows.

numpy's ``linalg`` routines take a stack of 3x3 matrices one LAPACK call at a time (about
1.4 us each: 20 ms for the 14 k windows of a real session, several times per linearisation).
For 3x3 blocks the Cholesky factor and its inverse are written out here element by element over
the whole stack (the operations of LAPACK's unblocked Cholesky, in the same order), a few dozen
vectorised operations whatever the number of blocks; other sizes fall back to ``numpy.linalg``.
Sums of per-sample blocks over windows of consecutive samples are contiguous reductions
(:func:`window_sum`), not ``numpy.add.at``.
"""

from __future__ import annotations

import numpy as np

from calib.types import Array, IntArray

__all__ = ["inverse_cholesky", "spd_inverse", "spd_inverse_soa", "window_sum"]


def _lower_inverse3(a00: Array, a10: Array, a11: Array, a20: Array, a21: Array,
                    a22: Array) -> tuple[Array, ...]:
    """The six entries ``m00, m10, m11, m20, m21, m22`` of ``L^-1`` (``cov = L L^T``) from the
    lower triangle of ``cov``, entry by entry over the stack."""
    with np.errstate(invalid="ignore", divide="ignore"):
        l00 = np.sqrt(a00)
        l10, l20 = a10 / l00, a20 / l00
        l11 = np.sqrt(a11 - l10 * l10)
        l21 = (a21 - l20 * l10) / l11
        l22 = np.sqrt(a22 - l20 * l20 - l21 * l21)
    if not (np.all(l00 > 0.0) and np.all(l11 > 0.0) and np.all(l22 > 0.0)):
        raise np.linalg.LinAlgError("Matrix is not positive definite")
    m00, m11, m22 = 1.0 / l00, 1.0 / l11, 1.0 / l22
    m10 = -l10 * m00 * m11
    m21 = -l21 * m11 * m22
    m20 = -(l20 * m00 + l21 * m10) * m22
    return m00, m10, m11, m20, m21, m22


def _entries(cov: Array) -> tuple[Array, ...]:
    """The lower triangle of a stack ``(..., 3, 3)``, row by row."""
    return (cov[..., 0, 0], cov[..., 1, 0], cov[..., 1, 1], cov[..., 2, 0], cov[..., 2, 1],
            cov[..., 2, 2])


def _symmetric_from_inverse_factor(m: tuple[Array, ...], out: Array) -> Array:
    """``out[i, j] = (L^-T L^-1)[i, j]`` from the entries of ``L^-1`` (indexing ``out[i][j]``
    along its first two axes)."""
    m00, m10, m11, m20, m21, m22 = m
    out[0][0] = m00 * m00 + m10 * m10 + m20 * m20
    out[1][1] = m11 * m11 + m21 * m21
    out[2][2] = m22 * m22
    out[0][1] = out[1][0] = m10 * m11 + m20 * m21
    out[0][2] = out[2][0] = m20 * m22
    out[1][2] = out[2][1] = m21 * m22
    return out


def inverse_cholesky(cov: Array) -> Array:
    """Batched inverse Cholesky factor ``L^-1`` with ``cov = L L^T``, shape as ``cov``.

    Parameters
    ----------
    cov : ndarray, shape (..., k, k)
        Symmetric positive definite blocks (only the lower triangle is read).

    Returns
    -------
    ndarray, shape (..., k, k)
        Lower triangular.

    Raises
    ------
    numpy.linalg.LinAlgError
        When a block is not positive definite.
    """
    if cov.shape[-2:] != (3, 3):
        lchol = np.linalg.cholesky(cov)
        return np.asarray(np.linalg.solve(lchol, np.broadcast_to(np.eye(cov.shape[-1]),
                                                                 cov.shape)))
    m00, m10, m11, m20, m21, m22 = _lower_inverse3(*_entries(cov))
    out = np.zeros(cov.shape)
    out[..., 0, 0], out[..., 1, 0], out[..., 1, 1] = m00, m10, m11
    out[..., 2, 0], out[..., 2, 1], out[..., 2, 2] = m20, m21, m22
    return out


def spd_inverse(cov: Array) -> Array:
    """Batched inverse of symmetric positive definite blocks, ``L^-T L^-1``, shape as ``cov``.

    Parameters
    ----------
    cov : ndarray, shape (..., k, k)
        Symmetric positive definite blocks (only the lower triangle is read for k = 3).

    Returns
    -------
    ndarray, shape (..., k, k)
        Symmetric.

    Raises
    ------
    numpy.linalg.LinAlgError
        When a block is not positive definite (k = 3) or singular (other k).
    """
    if cov.shape[-2:] != (3, 3):
        return np.asarray(np.linalg.inv(cov))
    out = np.empty(cov.shape)
    _symmetric_from_inverse_factor(_lower_inverse3(*_entries(cov)), np.moveaxis(out, (-2, -1),
                                                                              (0, 1)))
    return out


def spd_inverse_soa(cov: Array) -> Array:
    """:func:`spd_inverse` of 3x3 blocks stored block index last, shape (3, 3, N).

    Parameters
    ----------
    cov : ndarray, shape (3, 3, N)
        ``cov[:, :, k]`` is the k-th symmetric positive definite block.

    Returns
    -------
    ndarray, shape (3, 3, N)

    Raises
    ------
    numpy.linalg.LinAlgError
        When a block is not positive definite.
    """
    m = _lower_inverse3(cov[0, 0], cov[1, 0], cov[1, 1], cov[2, 0], cov[2, 1], cov[2, 2])
    return _symmetric_from_inverse_factor(m, np.empty(cov.shape))


def window_sum(v: Array, win: IntArray, w_count: int) -> Array:
    """Sum of ``v`` (N, ...) over each window: ``out[w] = sum of v[j] with win[j] == w``.

    ``win`` non-decreasing: contiguous slices summed in order (``numpy.add.reduceat``); empty
    windows get zeros.

    Parameters
    ----------
    v : ndarray, shape (N, ...)
    win : ndarray of int, shape (N,)
        Window of each row, non-decreasing, in ``0 .. w_count-1``.
    w_count : int

    Returns
    -------
    ndarray, shape (w_count, ...)
    """
    if v.shape[0] == w_count and np.array_equal(win, np.arange(w_count)):
        return v.copy()  # one row per window
    first = np.searchsorted(win, np.arange(w_count))
    out = np.zeros((w_count, *v.shape[1:]))
    full = first < np.searchsorted(win, np.arange(w_count), side="right")
    if v.shape[0]:
        out[full] = np.add.reduceat(v, first[full], axis=0)
    return out
