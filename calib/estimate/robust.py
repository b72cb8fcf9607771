"""The robust loss every back end uses, and its schedule: Huber first, then (by default) Cauchy.

Both losses act on whitened residuals ``s`` (in sigmas) and are least squares inside the
threshold ``k``, so clean data keep their full information and honest covariance. Outside,
Huber grows linearly (bounded influence) and Cauchy logarithmically (influence falling back
towards zero, which all but removes a slip burst or a mocap glitch). Cauchy is not convex, so
every back end starts with Huber from the linear initialiser and switches to Cauchy once that has
converged (:func:`loss_phases`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from calib.types import Array, LossName

__all__ = ["loss_phases", "robust_cost", "robust_weights", "scipy_loss"]


def loss_phases(loss: LossName) -> tuple[LossName, ...]:
    """The losses a back end minimises in turn for the final loss ``loss``.

    ``("huber",)`` for Huber, ``("huber", "cauchy")`` for Cauchy: Huber is convex and safe
    from the linear start; the Cauchy phase starts from its optimum.
    """
    return ("huber",) if loss == "huber" else ("huber", loss)


def robust_weights(s: Array, k: float, loss: LossName) -> Array:
    """IRLS weights ``rho'(s) / s`` of whitened residual norms ``s`` (sigmas), shape as ``s``.

    Weight 1 inside ``k``; outside, ``huber`` has weight ``k / s`` and ``cauchy``
    ``(k / s)^2``. ``k = inf`` is plain least squares.
    """
    s = np.asarray(s, dtype=float)
    w = np.ones_like(s)
    if not np.isfinite(k):
        return w
    big = s > k
    w[big] = k / s[big] if loss == "huber" else (k / s[big]) ** 2
    return w


def robust_cost(s: Array, k: float, loss: LossName) -> float:
    """Sum of the robust loss ``rho(s)`` over whitened norms ``s``; ``s^2 / 2`` inside ``k``.

    Outside ``k``: ``huber`` ``k s - k^2 / 2``; ``cauchy`` ``k^2 / 2 (1 + log(s^2 / k^2))``.
    Both are continuous with continuous slope at ``k``.
    """
    s = np.asarray(s, dtype=float)
    if not np.isfinite(k):
        return float(0.5 * np.sum(s**2))
    small = s <= k
    out = s[~small]
    tail = (k * out - 0.5 * k * k) if loss == "huber" else 0.5 * k * k * (
        1.0 + np.log((out / k) ** 2))
    return float(0.5 * np.sum(s[small] ** 2) + np.sum(tail))


def _scipy_cauchy(z: Array) -> Array:
    """Our Cauchy tail in scipy's form: ``rho(z), rho'(z), rho''(z)`` of ``z = (f / k)^2``."""
    out = np.empty((3, z.size))
    big = z > 1.0
    out[0] = np.where(big, 1.0 + np.log(np.where(big, z, 1.0)), z)
    out[1] = np.where(big, 1.0 / np.where(big, z, 1.0), 1.0)
    out[2] = np.where(big, -1.0 / np.where(big, z, 1.0) ** 2, 0.0)
    return out


def scipy_loss(loss: LossName) -> str | Callable[[Array], Array]:
    """The loss argument of ``scipy.optimize.least_squares`` (with ``f_scale = k``).

    scipy's own ``"huber"`` is ours; its ``"cauchy"`` is ``log(1 + z)`` everywhere, not least
    squares inside ``k``, so ours is passed as a callable of ``z = (f / f_scale)^2`` returning
    ``rho(z), rho'(z), rho''(z)``, shape (3, z.size); scipy's cost ``f_scale^2 / 2 rho(z)`` is
    then exactly :func:`robust_cost`.
    """
    return "huber" if loss == "huber" else _scipy_cauchy
