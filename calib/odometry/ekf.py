"""The odometry EKF on filterpy's ``ExtendedKalmanFilter``: frozen configuration, factory, filter.

The equations are in :mod:`calib.odometry.model`. Build a filter with :func:`make_filter` from an
:class:`OdometryConfig` (usually :meth:`OdometryConfig.from_calibration`); its noise, wheel matrix
and consider parameters come from the configuration only, and assigning ``F``, ``Q``, ``R``,
``B`` or the dimensions afterwards raises ``AttributeError``.

filterpy's ``ExtendedKalmanFilter`` has pitfalls, each handled here and tested in
``tests/test_odometry_ekf.py``:

- ``predict`` is linear (``x = F x + B u``): :meth:`OdometryEKF.predict` sets ``F`` to the
  analytic Jacobian at the prior state and ``Q`` for the interval, then filterpy's ``predict``
  calls the overridden :meth:`OdometryEKF.predict_x`, which integrates the exact SE(2) arc.
- ``predict_update`` evaluates ``H`` before predicting (and predicts linearly): it raises.
- nothing wraps theta after ``x + K y``: :meth:`OdometryEKF.update` wraps it to ``[-pi, pi)``.
- ``x`` is a column vector, so a 1-D ``z`` of length m minus an ``(m, 1)`` prediction
  broadcasts to ``(m, m)`` and silently turns ``x`` into a matrix: :meth:`OdometryEKF.update`
  takes ``z`` as shape ``(m,)`` or ``(m, 1)``, makes it a column, and checks the shapes of the
  prediction and the residual.

With a parameter covariance the filter is a Schmidt (consider) filter: the calibrated parameters
are the last entries of ``x`` and ``P``, filterpy's gain is computed for them, then their rows are
set to zero (they are never updated) and ``P`` is recomputed in Joseph form for that gain, which
is the consider covariance.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter
from numpy.typing import ArrayLike

from calib import kinematics, se2
from calib.errors import InputError
from calib.estimate.distributions import chi2_ppf
from calib.odometry import model as odom_model
from calib.robot import Calibration, Robot
from calib.types import MODEL_NAMES, Array, BoolArray, ModelName

__all__ = ["GyroNoise", "OdometryConfig", "OdometryEKF", "StepInfo", "config_summary",
           "make_filter"]


def _finite(owner: str, name: str, value: Any, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"{owner}.{name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{owner}.{name} must be finite, got {value!r}")
    if positive and v <= 0:
        raise InputError(f"{owner}.{name} must be positive, got {value!r}")
    if not positive and v < 0:
        raise InputError(f"{owner}.{name} must be >= 0, got {value!r}")
    return v


def _triple(owner: str, name: str, value: Any, *, positive: bool) -> tuple[float, float, float]:
    a = np.asarray(value, dtype=object)
    if a.shape != (3,):
        raise InputError(f"{owner}.{name} must have 3 entries, got shape {a.shape}")
    out = tuple(_finite(owner, f"{name}[{i}]", v, positive=positive) for i, v in enumerate(a))
    return out[0], out[1], out[2]


@dataclass(frozen=True)
class GyroNoise:
    """Noise of a yaw-rate gyro, as the filter assumes it.

    Attributes
    ----------
    sigma_radps : float
        White noise per sample, rad/s (the mean of ``k`` samples gets ``sigma^2 / k``).
    bias_sigma_radps : float
        Initial bias standard deviation, rad/s.
    bias_walk : float
        Bias random-walk density, rad/s/sqrt(s).
    """

    sigma_radps: float = 0.002
    bias_sigma_radps: float = 0.01
    bias_walk: float = 1e-4

    def __post_init__(self) -> None:
        _finite("GyroNoise", "sigma_radps", self.sigma_radps, positive=True)
        _finite("GyroNoise", "bias_sigma_radps", self.bias_sigma_radps)
        _finite("GyroNoise", "bias_walk", self.bias_walk)


@dataclass(frozen=True, eq=False)
class OdometryConfig:
    """Everything the odometry filter assumes; validated on construction, immutable.

    Build it with :meth:`from_calibration` (a calibration's robot and, for the consider
    treatment, its parameter covariance) or :meth:`for_robot`.

    Attributes
    ----------
    robot : Robot
        The (calibrated) robot: wheel geometry, encoder signs, ticks per revolution.
    model : {"shared", "per-wheel"}
        Parameter model of the consider parameters (and of ``param_cov``).
    param_cov : ndarray, shape (P, P), or None
        Covariance of the model's parameters in rad and m, in the order of
        :attr:`calib.kinematics.ParamModel.names`; None: the robot is taken as exact.
    slip_sigma : float
        Relative white wheel-rate slip per ``slip_tau_s`` (0.01 = 1 %).
    slip_tau_s : float
        Time step of the white slip, s (the simulator's integration step, 1 ms).
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (:class:`calib.estimate.noise.NoiseModel`;
        0: none).
    accel_sigma : (float, float, float)
        Acceleration noise densities of vx, vy (m/s^2/sqrt(Hz)) and omega (rad/s^2/sqrt(Hz)).
    gyro : GyroNoise or None
        Fuse a yaw-rate gyro (and estimate its bias); None: encoders only.
    gate : bool
        Gate slipping wheels (only with a gyro: without one a slipping wheel cannot be told
        from a real acceleration, and this flag has no effect).
    gate_prob : float
        Probability of the chi-square(1) gate (0.9999: 3.9 sigma).
    initial_pose_sigma : (float, float, float)
        Start pose standard deviations, m, m, rad.
    initial_twist_sigma : (float, float, float)
        Start twist standard deviations, m/s, m/s, rad/s.
    max_interval_s : float
        An encoder interval longer than this is a gap: predicted only, its increment unused.
    """

    robot: Robot
    model: ModelName = "per-wheel"
    param_cov: Array | None = None
    slip_sigma: float = 0.01
    slip_tau_s: float = 1e-3
    accel_sigma: tuple[float, float, float] = (0.5, 0.5, 2.0)
    gyro: GyroNoise | None = None
    gate: bool = True
    gate_prob: float = 0.9999
    initial_pose_sigma: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_twist_sigma: tuple[float, float, float] = (0.5, 0.5, 1.0)
    max_interval_s: float = 0.25
    wheel_walk: float = 0.0
    _derived: dict[str, Any] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        own = "OdometryConfig"
        if not isinstance(self.robot, Robot):
            raise InputError(f"{own}.robot must be a Robot, got {type(self.robot).__name__}")
        if self.model not in MODEL_NAMES:
            raise InputError(f"{own}.model must be one of {MODEL_NAMES}, got {self.model!r}")
        pm = kinematics.ParamModel.named(self.model, self.robot.n_wheels)
        if self.param_cov is not None:
            c = np.array(self.param_cov, dtype=float)
            if c.shape != (pm.size, pm.size):
                raise InputError(f"{own}.param_cov must have shape ({pm.size}, {pm.size}) for "
                                 f"the {self.model} model, got {c.shape}")
            if not np.all(np.isfinite(c)):
                raise InputError(f"{own}.param_cov must be finite")
            scale = max(float(np.abs(c).max()), 1e-300)
            if not np.allclose(c, c.T, rtol=0.0, atol=1e-9 * scale):
                raise InputError(f"{own}.param_cov must be symmetric")
            if np.linalg.eigvalsh(0.5 * (c + c.T)).min() < -1e-9 * scale:
                raise InputError(f"{own}.param_cov is not positive semi-definite")
            c = 0.5 * (c + c.T)
            c.setflags(write=False)
            object.__setattr__(self, "param_cov", c)
        _finite(own, "slip_sigma", self.slip_sigma)
        _finite(own, "slip_tau_s", self.slip_tau_s, positive=True)
        _finite(own, "wheel_walk", self.wheel_walk)
        object.__setattr__(self, "accel_sigma",
                           _triple(own, "accel_sigma", self.accel_sigma, positive=True))
        object.__setattr__(self, "initial_pose_sigma",
                           _triple(own, "initial_pose_sigma", self.initial_pose_sigma,
                                   positive=False))
        object.__setattr__(self, "initial_twist_sigma",
                           _triple(own, "initial_twist_sigma", self.initial_twist_sigma,
                                   positive=True))
        if self.gyro is not None and not isinstance(self.gyro, GyroNoise):
            raise InputError(f"{own}.gyro must be a GyroNoise or None")
        if not isinstance(self.gate, bool):
            raise InputError(f"{own}.gate must be True or False, got {self.gate!r}")
        p = _finite(own, "gate_prob", self.gate_prob, positive=True)
        if p >= 1.0:
            raise InputError(f"{own}.gate_prob must be below 1, got {self.gate_prob!r}")
        _finite(own, "max_interval_s", self.max_interval_s, positive=True)
        params = pm.reduce(self.robot.skew, self.robot.radius, self.robot.arm)
        alpha, radius, arm = pm.expand(params)
        beta = self.robot.beta
        dw = kinematics.wheel_matrix_jacobian(beta, alpha, radius, arm) @ pm.expansion
        derived = {
            "param_model": pm,
            "params": params,
            "w_matrix": kinematics.wheel_matrix(beta, alpha, radius, arm),
            "dw_dp": dw,
        }
        for v in derived.values():
            if isinstance(v, np.ndarray):
                v.setflags(write=False)
        self._derived.update(derived)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def from_calibration(cls, calibration: Calibration, *, consider: bool = True,
                         **options: Any) -> OdometryConfig:
        """A configuration from a calibration: its robot and, with ``consider``, its covariance.

        The file's covariance is in report units (skews in deg, lengths in m) over
        ``covariance_order``; the rows of the model's parameters are taken out of it (marker or
        clock offsets dropped) and converted to rad.

        Parameters
        ----------
        calibration : Calibration
        consider : bool
            Put the parameter covariance into the odometry covariance (Schmidt consider
            treatment). A calibration without covariance gives an exact robot either way.
        **options
            Any other :class:`OdometryConfig` field (``gyro``, ``slip_sigma``, ...).

        Raises
        ------
        InputError
            A covariance that lacks a parameter of the model or is not positive semi-definite.
        """
        pm = kinematics.ParamModel.named(calibration.model, calibration.robot.n_wheels)
        cov = None
        if consider and calibration.covariance is not None:
            order = list(calibration.covariance_order)
            missing = [n for n in pm.names if n not in order]
            if missing:
                raise InputError(f"calibration covariance lacks the parameters {missing} of "
                                 f"the {pm.name} model (it has {order})")
            idx = [order.index(n) for n in pm.names]
            rep = np.asarray(calibration.covariance, dtype=float)[np.ix_(idx, idx)]
            scale = pm.display_scale()
            cov = rep / np.outer(scale, scale)
        name: ModelName = "shared" if pm.name == "shared" else "per-wheel"
        return cls(calibration.robot, name, cov, **options)

    @classmethod
    def for_robot(cls, robot: Robot, **options: Any) -> OdometryConfig:
        """A configuration for a robot taken as exact (no consider parameters)."""
        return cls(robot, "per-wheel", None, **options)

    # ---------------------------------------------------------------- derived values
    @property
    def param_model(self) -> kinematics.ParamModel:
        """The parameter model of :attr:`model`."""
        pm: kinematics.ParamModel = self._derived["param_model"]
        return pm

    @property
    def params(self) -> Array:
        """The robot's model parameters (rad, m), shape (P,)."""
        p: Array = self._derived["params"]
        return p

    @property
    def w_matrix(self) -> Array:
        """Wheel matrix at :attr:`params`, shape (n, 3)."""
        w: Array = self._derived["w_matrix"]
        return w

    @property
    def dw_dp(self) -> Array | None:
        """``dW/dp`` of the consider parameters, shape (n, 3, P); None without them."""
        if self.param_cov is None:
            return None
        d: Array = self._derived["dw_dp"]
        return d

    @property
    def n_wheels(self) -> int:
        """Number of wheels n."""
        return self.robot.n_wheels

    @property
    def layout(self) -> odom_model.StateLayout:
        """Where the state entries sit."""
        return odom_model.StateLayout(self.n_wheels, self.gyro is not None, self.n_consider)

    @property
    def n_est(self) -> int:
        """Number of estimated state entries (``6 + 2n``, one more with the gyro bias)."""
        return self.layout.n_est

    @property
    def n_consider(self) -> int:
        """Number of consider parameters (0 without a parameter covariance)."""
        return 0 if self.param_cov is None else self.param_model.size

    @property
    def dim(self) -> int:
        """Length of the filter state, ``n_est + n_consider``."""
        return self.n_est + self.n_consider

    @property
    def tick_rad(self) -> float:
        """One encoder tick in rad."""
        return 2.0 * math.pi / float(self.robot.ticks_per_rev)

    @property
    def quant_var(self) -> float:
        """Variance of a count's quantisation error, rad^2 (``tick^2 / 12``)."""
        return self.tick_rad**2 / 12.0

    @property
    def gating(self) -> bool:
        """Whether slip gating is active (``gate`` and a gyro)."""
        return self.gate and self.gyro is not None

    @property
    def gate_threshold(self) -> float:
        """The chi-square(1) quantile of :attr:`gate_prob`."""
        return float(chi2_ppf(self.gate_prob, 1))

    @property
    def accel_var(self) -> Array:
        """Squared acceleration noise densities, shape (3,)."""
        return np.square(np.asarray(self.accel_sigma, dtype=float))

    @property
    def bias_var_rate(self) -> float:
        """Squared bias random-walk density, (rad/s)^2/s (0 without a gyro)."""
        return 0.0 if self.gyro is None else self.gyro.bias_walk**2

    def initial_state(self, start_pose: ArrayLike = (0.0, 0.0, 0.0)) -> tuple[Array, Array]:
        """Start state and covariance, shapes (D,) and (D, D); the robot starts at rest.

        The first sample's quantisation errors ``e_cur`` have variance :attr:`quant_var`.

        Parameters
        ----------
        start_pose : array_like, shape (3,)
            Start pose (m, m, rad).
        """
        pose = np.asarray(start_pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise InputError(f"start pose must be 3 finite numbers, got {start_pose!r}")
        lay = self.layout
        x = np.zeros(self.dim)
        x[odom_model.POSE] = pose
        x[2] = se2.wrap_angle(pose[2])
        var = np.zeros(self.n_est)
        var[odom_model.POSE] = np.square(self.initial_pose_sigma)
        var[odom_model.TWIST] = np.square(self.initial_twist_sigma)
        if self.gyro is not None:
            var[odom_model.BIAS] = self.gyro.bias_sigma_radps**2
        var[lay.e_cur] = self.quant_var
        p = np.zeros((self.dim, self.dim))
        p[: self.n_est, : self.n_est] = np.diag(var)
        if self.param_cov is not None:
            x[self.n_est:] = self.params
            p[self.n_est:, self.n_est:] = self.param_cov
        return x, p

    def measurement_noise(self, dphi: Array, dt: ArrayLike, gyro_spacing: ArrayLike) -> Array:
        """Diagonal measurement variances, shape (..., n + 1) with the gyro, else (..., n).

        Parameters
        ----------
        dphi : ndarray, shape (..., n)
            Measured wheel increments, rad.
        dt : array_like, shape (...)
            Interval length, s.
        gyro_spacing : array_like, shape (...)
            Knot spacing of the gyro measurement, s (:mod:`calib.odometry.gyro`): its variance is
            ``sigma^2 * spacing / dt``. Ignored without a gyro; 0 (no gyro measurement) gives
            variance 1, for a row that the caller leaves out or zeroes.
        """
        wv = odom_model.wheel_variance(dphi, dt, self.slip_sigma, self.slip_tau_s,
                                       self.wheel_walk)
        if self.gyro is None:
            return wv
        sp = np.asarray(gyro_spacing, dtype=float)
        g = np.where(sp > 0, self.gyro.sigma_radps**2 * sp / np.asarray(dt, dtype=float), 1.0)
        return np.concatenate([wv, g[..., None]], axis=-1)


@dataclass(frozen=True)
class StepInfo:
    """What one encoder interval did.

    Attributes
    ----------
    gap : bool
        The interval was a gap (predicted only).
    gated : ndarray of bool, shape (n,)
        Wheels down-weighted by the slip gate.
    d2 : ndarray, shape (n,)
        Their first-pass gate statistics (0 when not tested).
    gyro_gated : bool
        The gyro's reading was down-weighted (the wheels and the motion contradict it).
    gyro_d2 : float
        Its first-pass gate statistic (0 when not tested).
    """

    gap: bool
    gated: BoolArray
    d2: Array
    gyro_gated: bool = False
    gyro_d2: float = 0.0


_LOCKED = frozenset({"F", "Q", "R", "B", "dim_x", "dim_z", "dim_u", "config"})


class OdometryEKF(ExtendedKalmanFilter):  # type: ignore[misc]  # filterpy is untyped
    """filterpy's EKF with the odometry model; build it with :func:`make_filter`.

    ``x`` (shape (D, 1)) is pose, twist, [bias], [consider parameters]; ``P`` its covariance.
    Per encoder interval call :meth:`step` (or :meth:`predict` then :meth:`update` yourself).
    """

    K: Array  # the gain of the last update (filterpy's attribute), shape (D, m)

    def __init__(self, config: OdometryConfig, start_pose: ArrayLike = (0.0, 0.0, 0.0)) -> None:
        if not isinstance(config, OdometryConfig):
            raise InputError("OdometryEKF needs an OdometryConfig (use make_filter)")
        self.__dict__["_unlocked"] = True
        n = config.n_wheels
        super().__init__(dim_x=config.dim, dim_z=n + (1 if config.gyro is not None else 0))
        self.config = config
        x0, p0 = config.initial_state(start_pose)
        self.x = x0[:, None]
        self.P = p0
        self.x_prior, self.P_prior = self.x.copy(), self.P.copy()
        self.x_post, self.P_post = self.x.copy(), self.P.copy()
        self.Q = np.zeros((config.dim, config.dim))
        self.R = np.eye(self.dim_z)
        self._dt = 0.0
        self._predicted = x0[: config.n_est]
        self._n_est = config.n_est
        self._layout = config.layout
        self._w = config.w_matrix
        self._dw = config.dw_dp
        self._threshold = config.gate_threshold
        self.__dict__["_unlocked"] = False

    # ---------------------------------------------------------------- configuration lock
    def __setattr__(self, name: str, value: Any) -> None:
        if name in _LOCKED and not self.__dict__.get("_unlocked", False):
            raise AttributeError(f"OdometryEKF.{name} comes from its OdometryConfig; build a new "
                                 "filter with make_filter instead of setting attributes")
        super().__setattr__(name, value)

    @contextmanager
    def _internal(self) -> Iterator[None]:
        self.__dict__["_unlocked"] = True
        try:
            yield
        finally:
            self.__dict__["_unlocked"] = False

    # ---------------------------------------------------------------- views
    @property
    def state(self) -> Array:
        """The state as a flat array, shape (D,)."""
        return np.asarray(self.x[:, 0], dtype=float)

    @property
    def pose(self) -> Array:
        """Pose ``(x, y, theta)``, shape (3,)."""
        return self.state[odom_model.POSE].copy()

    @property
    def twist(self) -> Array:
        """Body twist ``(vx, vy, omega)``, shape (3,)."""
        return self.state[odom_model.TWIST].copy()

    @property
    def pose_cov(self) -> Array:
        """Pose covariance, shape (3, 3)."""
        return np.array(self.P[odom_model.POSE, odom_model.POSE])

    @property
    def twist_cov(self) -> Array:
        """Twist covariance, shape (3, 3)."""
        return np.array(self.P[odom_model.TWIST, odom_model.TWIST])

    # ---------------------------------------------------------------- predict
    def predict(self, dt: float) -> None:  # type: ignore[override]
        """Predict over an interval: F is the Jacobian at the prior state, x the exact arc.

        Parameters
        ----------
        dt : float
            Interval length in s, positive.
        """
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise InputError(f"prediction interval must be positive and finite, got {dt!r}")
        cfg = self.config
        ne = self._n_est
        new, f, q = odom_model.predict_model(self.state[:ne], dt, self._layout, cfg.accel_var,
                                             cfg.bias_var_rate, cfg.quant_var)
        big_f = np.eye(cfg.dim)
        big_f[:ne, :ne] = f
        big_q = np.zeros((cfg.dim, cfg.dim))
        big_q[:ne, :ne] = q
        with self._internal():
            self.F = big_f
            self.Q = big_q
        self._dt = dt
        self._predicted = new
        super().predict()  # x via self.predict_x, then P = F P F^T + Q
        self.P = 0.5 * (self.P + self.P.T)
        self.P_prior = self.P.copy()

    def predict_x(self, u: Any = 0) -> None:
        """The state propagation filterpy's ``predict`` calls: the exact SE(2) arc.

        :meth:`predict` computed it with ``F`` and ``Q`` (one call of
        :func:`calib.odometry.model.predict_model`); this puts it into ``x``.
        """
        x = self.x.copy()
        x[: self._n_est, 0] = self._predicted
        self.x = x

    def predict_update(self, *args: Any, **kwargs: Any) -> None:
        """Refused: filterpy's version linearises H before predicting, and predicts linearly."""
        raise NotImplementedError("OdometryEKF.predict_update is not supported: filterpy "
                                  "evaluates H before the prediction; call predict, then update")

    # ---------------------------------------------------------------- update
    def update(self, z: ArrayLike, HJacobian: Callable[..., Any],
               Hx: Callable[..., Any], R: ArrayLike | None = None, args: Any = (),
               hx_args: Any = (), residual: Callable[..., Any] = np.subtract) -> None:
        """filterpy's Joseph-form update with a column ``z``, consider rows and theta wrapped.

        Parameters
        ----------
        z : array_like, shape (m,) or (m, 1)
            The measurement; a 1-D ``z`` is made a column (never broadcast).
        HJacobian, Hx : callable
            ``H(x) -> (m, D)`` and ``h(x) -> (m, 1)`` (or ``(m,)``), evaluated at the prior.
        R : array_like, shape (m, m)
            Measurement covariance for this update (required: m varies).
        args, hx_args, residual
            As filterpy's ``update``; ``residual`` must return shape (m, 1).

        Raises
        ------
        InputError
            A ``z`` that is not a vector, or shapes of h, H, R or the residual that do not match.
        """
        zc = np.asarray(z, dtype=float)
        if zc.ndim == 1:
            zc = zc[:, None]
        if zc.ndim != 2 or zc.shape[1] != 1:
            raise InputError(f"measurement z must have shape (m,) or (m, 1), got {zc.shape}")
        m = zc.shape[0]
        if R is None:
            raise InputError("OdometryEKF.update needs the measurement covariance R")
        r = np.asarray(R, dtype=float)
        if r.shape != (m, m):
            raise InputError(f"R must have shape ({m}, {m}), got {r.shape}")
        if not isinstance(args, tuple):
            args = (args,)
        if not isinstance(hx_args, tuple):
            hx_args = (hx_args,)
        x0, p0 = self.x.copy(), self.P.copy()
        h_mat = np.asarray(HJacobian(x0, *args), dtype=float)
        if h_mat.shape != (m, self.dim_x):
            raise InputError(f"H must have shape ({m}, {self.dim_x}), got {h_mat.shape}")

        def hx_column(x: Array, *a: Any) -> Array:
            out = np.asarray(Hx(x, *a), dtype=float).reshape(-1, 1)
            if out.shape != (m, 1):
                raise InputError(f"h(x) must have {m} entries, got {out.shape[0]}")
            return out

        def checked_residual(a: Array, b: Array) -> Array:
            out = np.asarray(residual(a, b), dtype=float)
            if out.shape != (m, 1):
                raise InputError(f"the residual must have shape ({m}, 1), got {out.shape}")
            return out

        super().update(zc, lambda x, *a: h_mat, hx_column, R=r, hx_args=hx_args,
                       residual=checked_residual)
        ne = self._n_est
        if self.dim_x > ne:  # Schmidt: consider parameters are never updated
            k = np.array(self.K, dtype=np.float64)
            k[ne:, :] = 0.0
            self.K = k
            self.x = x0 + k @ self.y
            ikh = np.eye(self.dim_x) - k @ h_mat
            self.P = ikh @ p0 @ ikh.T + k @ r @ k.T
        x = self.x.copy()
        x[2, 0] = se2.wrap_angle(x[2, 0])
        self.x = x
        self.P = 0.5 * (self.P + self.P.T)
        self.x_post, self.P_post = self.x.copy(), self.P.copy()

    # ---------------------------------------------------------------- one interval
    def step(self, dphi: ArrayLike, dt: float, gyro_mean: float | None = None,
             gyro_spacing_s: float = 0.0, *, gap: bool = False) -> StepInfo:
        """One encoder interval: predict, gate the wheels, update.

        Parameters
        ----------
        dphi : array_like, shape (n,)
            Wheel angle increments over the interval, rad, positive along the drive direction.
        dt : float
            Interval length, s.
        gyro_mean : float, optional
            Mean yaw rate over the interval from the gyro, rad/s (needs a gyro config;
            :func:`calib.odometry.gyro.interval_rate`).
        gyro_spacing_s : float
            Knot spacing of that measurement, s (0: no gyro measurement).
        gap : bool
            Predict only (the increment is not used).

        Returns
        -------
        StepInfo
        """
        n = self.config.n_wheels
        d = np.asarray(dphi, dtype=float).reshape(-1)
        if d.shape != (n,) or not np.all(np.isfinite(d)):
            raise InputError(f"wheel increments must be {n} finite numbers, got {dphi!r}")
        self.predict(dt)
        none = StepInfo(gap, np.zeros(n, dtype=bool), np.zeros(n))
        if gap:
            self.update_skipped()
            return none
        cfg = self.config
        g = None
        if cfg.gyro is not None and gyro_spacing_s > 0 and gyro_mean is not None:
            g = float(gyro_mean)
            if not math.isfinite(g):
                raise InputError(f"gyro mean must be finite, got {gyro_mean!r}")
        ne = self._n_est
        h, hs, hp = odom_model.measurement_model(self.state[:ne], self._dt, self._layout, self._w,
                                            self._dw)
        r = cfg.measurement_noise(d, self._dt, gyro_spacing_s)
        z = d if g is None else np.concatenate([d, [g]])
        m = z.shape[0]
        h_full = np.zeros((m, cfg.dim))
        h_full[:, :ne] = hs[:m]
        if hp is not None:
            h_full[:, ne:] = hp[:m]
        h, r = h[:m], r[:m]
        if not (cfg.gating and g is not None):
            self.update(z, lambda x: h_full, lambda x: h, R=np.diag(r))
            return none
        s = h_full @ self.P @ h_full.T + np.diag(r)
        r, _, gated, d2 = odom_model.gate_measurements(z - h, s, r, self._threshold)
        self.update(z, lambda x: h_full, lambda x: h, R=np.diag(r))
        return StepInfo(False, gated[:n], d2[:n], bool(gated[n]), float(d2[n]))

    def update_skipped(self) -> None:
        """Record that no measurement was fused (filterpy's ``update(None)`` bookkeeping)."""
        self.z = np.array([[None] * self.dim_z]).T
        self.x_post, self.P_post = self.x.copy(), self.P.copy()


def make_filter(config: OdometryConfig, start_pose: ArrayLike = (0.0, 0.0, 0.0)) -> OdometryEKF:
    """Build the odometry EKF from its configuration.

    Parameters
    ----------
    config : OdometryConfig
    start_pose : array_like, shape (3,)
        Start pose in the odom frame (m, m, rad); the identity by default.

    Returns
    -------
    OdometryEKF
    """
    return OdometryEKF(config, start_pose)


def config_summary(config: OdometryConfig) -> Mapping[str, Any]:
    """The configuration as plain values (for a ``--json`` summary)."""
    return {
        "robot": config.robot.name,
        "model": config.model,
        "consider": config.param_cov is not None,
        "slip_sigma": config.slip_sigma,
        "slip_tau_s": config.slip_tau_s,
        "wheel_walk": config.wheel_walk,
        "accel_sigma": list(config.accel_sigma),
        "gyro": None if config.gyro is None else {
            "sigma_radps": config.gyro.sigma_radps,
            "bias_sigma_radps": config.gyro.bias_sigma_radps,
            "bias_walk": config.gyro.bias_walk,
        },
        "gating": config.gating,
        "gate_prob": config.gate_prob,
        "max_interval_s": config.max_interval_s,
    }
