"""The omni-wheel kinematic model of CONVENTIONS section 1, with skew angles.

Wheel ``i`` has nominal drive direction ``beta_i``, skew ``alpha_i``, radius ``r_i`` and arm
``L_i``. Its angular rate, positive when the contact point moves along the drive direction, is

    w_i = (1 / r_i) [cos(beta_i - alpha_i) vx + sin(beta_i - alpha_i) vy + L_i cos(alpha_i) omega]

so ``w = W @ (vx, vy, omega)`` with the *wheel matrix* ``W`` (rows per wheel). At zero skew
``W = (1/r) A`` with the seed's eq. 2 (its rows for beta = 0, 120, 240 deg). The seed's eq. 17
prints ``-cos(alpha_i) r`` in its third column: ``r`` there is a misprint for ``L`` (a wheel rate
needs a length times omega, and eq. 2 has ``L``), and the minus sign is the opposite spin
convention; see ``tests/test_kinematics.py`` for both checks.

Two parameter models share one code path. The *per-wheel* vector is
``q = (alpha_1..n [rad], r_1..n [m], L_1..n [m])``; the *shared* vector is
``p = (alpha_1..n [rad], r [m], L [m])`` and maps to ``q = E @ p`` with a constant expansion
matrix ``E``. Every function on parameters takes the per-wheel arrays; :class:`ParamModel`
converts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calib import se2
from calib.types import MODEL_NAMES, Array

#: The parameter models (the names of :data:`calib.types.MODEL_NAMES`).
MODELS = MODEL_NAMES


def wheel_matrix(beta: ArrayLike, alpha: ArrayLike, radius: ArrayLike, arm: ArrayLike) -> Array:
    """Wheel matrix ``W`` with ``w = W @ (vx, vy, omega)``.

    Parameters
    ----------
    beta : array_like, shape (n,)
        Nominal drive directions in rad from body +x, CCW.
    alpha : array_like, shape (n,)
        Skew angles in rad; the actual drive direction is ``beta - alpha``.
    radius : array_like, shape (n,)
        Wheel radii in m.
    arm : array_like, shape (n,)
        Distances of the wheel contact points from the centre in m.

    Returns
    -------
    ndarray, shape (n, 3)
        Rows ``(1/r_i) [cos(beta_i - alpha_i), sin(beta_i - alpha_i), L_i cos(alpha_i)]`` in
        rad/m, rad/m, rad/rad.
    """
    beta, alpha, radius, arm = (np.asarray(v, dtype=float) for v in (beta, alpha, radius, arm))
    d = beta - alpha
    return np.stack([np.cos(d), np.sin(d), arm * np.cos(alpha)], axis=-1) / radius[:, None]


def wheel_matrix_jacobian(
    beta: ArrayLike, alpha: ArrayLike, radius: ArrayLike, arm: ArrayLike
) -> Array:
    """Partial derivatives of :func:`wheel_matrix` with respect to ``q = (alpha, r, L)``.

    Returns
    -------
    ndarray, shape (n, 3, 3n)
        ``J[i, j, k] = dW[i, j] / dq[k]``; only the entries of wheel ``i``'s own parameters
        (``k = i, n + i, 2n + i``) are non-zero.
    """
    beta, alpha, radius, arm = (np.asarray(v, dtype=float) for v in (beta, alpha, radius, arm))
    n = beta.shape[0]
    w = wheel_matrix(beta, alpha, radius, arm)
    d = beta - alpha
    jac = np.zeros((n, 3, 3 * n))
    idx = np.arange(n)
    jac[idx, :, idx] = np.stack([np.sin(d), -np.cos(d), -arm * np.sin(alpha)], -1) / radius[:, None]
    jac[idx, :, n + idx] = -w / radius[:, None]
    jac[idx, 2, 2 * n + idx] = np.cos(alpha) / radius
    return jac


def inverse_kinematics(w_matrix: ArrayLike, twist: ArrayLike) -> Array:
    """Wheel rates (or angle increments) from body twists (or displacements).

    Parameters
    ----------
    w_matrix : array_like, shape (n, 3)
        Wheel matrix from :func:`wheel_matrix`.
    twist : array_like, shape (3,) or (N, 3)
        ``(vx, vy, omega)`` in m/s, m/s, rad/s (or a displacement in m, m, rad).

    Returns
    -------
    ndarray, shape (n,) or (N, n)
        Wheel rates in rad/s (or angle increments in rad).
    """
    return np.asarray(twist, dtype=float) @ np.asarray(w_matrix, dtype=float).T


def forward_matrix(w_matrix: ArrayLike) -> Array:
    """The matrix ``F`` with twist ``= F @ w``: the inverse (or, for n > 3, pseudo-inverse) of W.

    Parameters
    ----------
    w_matrix : array_like, shape (n, 3)

    Returns
    -------
    ndarray, shape (3, n)
    """
    w = np.asarray(w_matrix, dtype=float)
    if w.shape[0] == 3:
        return np.linalg.inv(w)
    return np.linalg.pinv(w)


def forward_kinematics(w_matrix: ArrayLike, wheel_rates: ArrayLike) -> Array:
    """Body twists (or displacements) from wheel rates (or angle increments).

    Parameters
    ----------
    w_matrix : array_like, shape (n, 3)
    wheel_rates : array_like, shape (n,) or (N, n)
        Wheel rates in rad/s (or angle increments in rad), positive along the drive direction.

    Returns
    -------
    ndarray, shape (3,) or (N, 3)
    """
    return np.asarray(wheel_rates, dtype=float) @ forward_matrix(w_matrix).T


def forward_kinematics_jacobian(
    beta: ArrayLike, alpha: ArrayLike, radius: ArrayLike, arm: ArrayLike, wheel_angles: ArrayLike
) -> tuple[Array, Array]:
    """Body displacements and their partial derivatives with respect to ``q = (alpha, r, L)``.

    Uses ``d(W^-1)/dq = -W^-1 (dW/dq) W^-1`` (square W, n = 3).

    Parameters
    ----------
    beta, alpha, radius, arm : array_like, shape (n,)
        As for :func:`wheel_matrix`.
    wheel_angles : array_like, shape (N, n)
        Wheel angle increments in rad.

    Returns
    -------
    xi : ndarray, shape (N, 3)
        Body displacements.
    dxi_dq : ndarray, shape (N, 3, 3n)
        Their partials with respect to the per-wheel parameter vector.
    """
    w = wheel_matrix(beta, alpha, radius, arm)
    f = forward_matrix(w)
    phi = np.asarray(wheel_angles, dtype=float)
    xi = phi @ f.T
    dw = wheel_matrix_jacobian(beta, alpha, radius, arm)  # (n, 3, P)
    # dxi/dq_k = -F (dW/dq_k) xi, linear in xi: one (N, 3) x (3, 3P) product with the map
    # m[j, a, k] = (F dW/dq_k)[a, j].
    m = np.einsum("ai,ijk->jak", f, dw)
    return xi, -(xi @ m.reshape(3, -1)).reshape(xi.shape[0], 3, -1)


def ticks_to_angles(ticks: ArrayLike, ticks_per_rev: float, encoder_sign: ArrayLike) -> Array:
    """Wheel angles in rad, positive along the drive direction, from counter ticks.

    Parameters
    ----------
    ticks : array_like, shape (N, n)
        Tick counts (cumulative or increments) in the counter's sign.
    ticks_per_rev : float
        Ticks per wheel revolution (counts per motor turn x quadrature x gear ratio).
    encoder_sign : array_like, shape (n,)
        +1 or -1 per wheel, the counter's sign relative to our positive rotation.

    Returns
    -------
    ndarray, shape (N, n)
    """
    sign = np.asarray(encoder_sign, dtype=float)
    return np.asarray(ticks, dtype=float) * sign * (2.0 * np.pi / float(ticks_per_rev))


def angles_to_ticks(angles: ArrayLike, ticks_per_rev: float, encoder_sign: ArrayLike) -> Array:
    """Inverse of :func:`ticks_to_angles` (no quantisation), shape as ``angles``."""
    sign = np.asarray(encoder_sign, dtype=float)
    return np.asarray(angles, dtype=float) * sign * (float(ticks_per_rev) / (2.0 * np.pi))


def dead_reckon(
    w_matrix: ArrayLike,
    tick_increments: ArrayLike,
    ticks_per_rev: float,
    encoder_sign: ArrayLike,
    start: ArrayLike = (0.0, 0.0, 0.0),
    continuous_heading: bool = False,
) -> Array:
    """Integrate tick increments into poses with exact SE(2) arcs.

    Each sample's wheel angle increments are mapped to a body displacement by the forward
    kinematics (constant twist over the sample) and composed with :func:`calib.se2.integrate`.
    This is the one dead reckoner of the package.

    Parameters
    ----------
    w_matrix : array_like, shape (n, 3)
    tick_increments : array_like, shape (N, n)
        Ticks counted during each sample, in the counter's sign.
    ticks_per_rev : float
    encoder_sign : array_like, shape (n,)
    start : array_like, shape (3,)
        Start pose in the world frame.
    continuous_heading : bool
        Return the heading as the start heading plus the running sum of the increments
        (unwrapped, comparable with an unwrapped ground truth) instead of wrapped to
        ``[-pi, pi)``.

    Returns
    -------
    ndarray, shape (N + 1, 3)
        The start pose followed by the pose after each sample (m, m, rad).
    """
    phi = ticks_to_angles(tick_increments, ticks_per_rev, encoder_sign)
    inc = forward_kinematics(w_matrix, phi)
    poses = se2.integrate(start, inc)
    if continuous_heading:
        heading0 = np.asarray(start, dtype=float).reshape(3)[2]
        poses[:, 2] = heading0 + np.concatenate([[0.0], np.cumsum(inc[:, 2])])
    return poses


@dataclass(frozen=True)
class ParamModel:
    """A parameter model: names, expansion to the per-wheel vector, and units.

    Build one with :meth:`shared` or :meth:`per_wheel`, or :meth:`named`.
    """

    name: str
    n_wheels: int
    names: tuple[str, ...]
    expansion: Array  # (3n, P): q = expansion @ p

    @classmethod
    def shared(cls, n_wheels: int = 3) -> ParamModel:
        """Skews per wheel, one radius, one arm: ``p = (alpha_1..n, r, L)``."""
        n = n_wheels
        e = np.zeros((3 * n, n + 2))
        e[:n, :n] = np.eye(n)
        e[n : 2 * n, n] = 1.0
        e[2 * n :, n + 1] = 1.0
        names = (*[f"skew_{i + 1}" for i in range(n)], "radius", "arm")
        return cls("shared", n, names, e)

    @classmethod
    def per_wheel(cls, n_wheels: int = 3) -> ParamModel:
        """Skew, radius and arm per wheel: ``p = q = (alpha_1..n, r_1..n, L_1..n)``."""
        n = n_wheels
        names = (
            *[f"skew_{i + 1}" for i in range(n)],
            *[f"radius_{i + 1}" for i in range(n)],
            *[f"arm_{i + 1}" for i in range(n)],
        )
        return cls("per-wheel", n, names, np.eye(3 * n))

    @classmethod
    def named(cls, name: str, n_wheels: int = 3) -> ParamModel:
        """The model called ``shared`` or ``per-wheel``."""
        if name == "shared":
            return cls.shared(n_wheels)
        if name in ("per-wheel", "per_wheel"):
            return cls.per_wheel(n_wheels)
        raise ValueError(f"unknown model {name!r}: expected one of {', '.join(MODELS)}")

    @property
    def size(self) -> int:
        """Number of parameters P."""
        return self.expansion.shape[1]

    def expand(self, p: ArrayLike) -> tuple[Array, Array, Array]:
        """Per-wheel ``(alpha, radius, arm)``, each shape (n,), from the model vector ``p``."""
        q = self.expansion @ np.asarray(p, dtype=float)
        n = self.n_wheels
        return q[:n], q[n : 2 * n], q[2 * n :]

    def reduce(self, alpha: ArrayLike, radius: ArrayLike, arm: ArrayLike) -> Array:
        """Model vector from per-wheel values (least-squares average where the model shares)."""
        q = np.concatenate([np.asarray(v, dtype=float).ravel() for v in (alpha, radius, arm)])
        return np.linalg.lstsq(self.expansion, q, rcond=None)[0]

    def display_scale(self) -> Array:
        """Factors from internal units (rad, m) to report units (deg, m), shape (P,)."""
        return np.array([np.degrees(1.0) if n.startswith("skew") else 1.0 for n in self.names])
