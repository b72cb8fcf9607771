"""Robot and calibration files (CONVENTIONS section 2): values, validation, YAML I/O, presets.

A :class:`Robot` holds what the kinematic model needs: per-wheel drive direction, encoder sign,
radius, arm and skew, and the tick resolution. A :class:`Calibration` is a robot with fitted
values plus their uncertainty and fit summary; every reader of robot files also takes a
calibration file (:func:`load_robot`).
"""

from __future__ import annotations

import difflib
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib import kinematics
from calib.errors import RobotFileError
from calib.json_types import to_json_types
from calib.robot_checks import (
    MAX_DIRECTION_CONDITION,
    check_uncertainty,
    direction_condition,
)
from calib.types import Array, PathLike
from calib.yaml_fields import (
    bool_field,
    check_fields,
    float_field,
    is_number,
    load_yaml,
    mapping_field,
    name_field,
    number_matrix,
    plain_number,
    quote,
    write_yaml,
)

ROBOT_FORMAT = "omnical-robot/1"
CALIBRATION_FORMAT = "omnical-calibration/1"
DEFAULT_TOPICS = {"joints": "/joint_states", "pose": "/mocap/pose", "imu": "/imu"}
#: Names of the built-in robots (:meth:`Robot.preset`).
PRESETS = ("omr4", "optiodom-omni3")

#: The fields each mapping of a robot or calibration file may have (CONVENTIONS section 2);
#: any other key is an error that names the closest of these.
TOP_FIELDS = ("format", "name", "ticks_per_rev", "encoder_cpr", "quadrature", "gear_ratio",
              "wheels", "topics", "model", "mocap_extrinsic", "covariance", "fit", "noise")
WHEEL_FIELDS = ("name", "beta_deg", "encoder_sign", "radius_m", "arm_m", "skew_deg", "std")
STD_FIELDS = ("radius_m", "arm_m", "skew_deg")
EXTRINSIC_FIELDS = ("x_m", "y_m", "yaw_deg", "estimated")
COVARIANCE_FIELDS = ("order", "matrix")
NOISE_FIELDS = ("slip", "mocap_sigma_mm", "mocap_sigma_deg", "wheel_walk", "stamp_jitter_ms",
                "estimated")

#: Ranges a robot file's values must lie in: far beyond any real robot, but where the model's
#: arithmetic cannot overflow (a radius of 1e-300 m or an arm of 1e308 m is a typing mistake).
LENGTH_RANGE_M = (1e-6, 1e3)
TICKS_PER_REV_RANGE = (1.0, 1e12)
ANGLE_RANGE_DEG = 360.0
OFFSET_RANGE_M = 1e3
NOISE_MAX = {"slip": 10.0, "mocap_sigma_mm": 1e4, "mocap_sigma_deg": 360.0, "wheel_walk": 10.0,
             "stamp_jitter_ms": 1e3}
@dataclass(frozen=True)
class Wheel:
    """One wheel: name, nominal drive direction, encoder sign and its (fitted) geometry.

    Attributes
    ----------
    name : str
        Joint name, as in the logs.
    beta_deg : float
        Nominal drive direction in deg from body +x, CCW.
    encoder_sign : int
        +1 or -1: the counter's sign relative to our positive wheel rotation.
    radius_m, arm_m : float
        Wheel radius and arm (distance of the contact point from the centre) in m.
    skew_deg : float
        Skew angle in deg; the actual drive direction is ``beta - skew``.
    """

    name: str
    beta_deg: float
    encoder_sign: int
    radius_m: float
    arm_m: float
    skew_deg: float = 0.0


@dataclass(frozen=True)
class Topics:
    """ROS topic names of a robot's logs."""

    joints: str = DEFAULT_TOPICS["joints"]
    pose: str = DEFAULT_TOPICS["pose"]
    imu: str = DEFAULT_TOPICS["imu"]


@dataclass(frozen=True)
class Robot:
    """A robot's kinematic description; build with :meth:`from_yaml`, :meth:`preset` & co.

    Attributes
    ----------
    name : str
    ticks_per_rev : float
        Ticks per wheel revolution (counts x quadrature x gear ratio).
    wheels : tuple of Wheel
        In encoder order.
    topics : Topics
    """

    name: str
    ticks_per_rev: float
    wheels: tuple[Wheel, ...]
    topics: Topics = field(default_factory=Topics)

    # ---------------------------------------------------------------- constructors
    @classmethod
    def nominal_omr4(cls) -> Robot:
        """OMR IV of the seed: 80 mm Interroll wheels (r = 0.04 m), L = 0.2 m, 28 000 ticks/rev.

        28 000 = 500 counts per motor turn (Maxon MR type L) x 4 (quadrature) x 14 (GP 32 C).
        The seed gives no arm; 0.2 m fits its 550 mm maximal diameter with the wheel width.
        """
        wheels = tuple(
            Wheel(f"wheel_{i + 1}", beta, 1, 0.04, 0.2, 0.0)
            for i, beta in enumerate((0.0, 120.0, 240.0))
        )
        return cls("omr4", 500 * 4 * 14, wheels)

    @classmethod
    def optiodom_omni3(cls) -> Robot:
        """The OptiOdom omni3 robot: 12 x 1024 ticks/rev, wheel diameter 0.102 m, L = 0.195 m.

        In our convention its drive directions are 30, 150, 270 deg and every counter counts
        against our positive rotation (encoder_sign = -1).
        """
        wheels = tuple(
            Wheel(f"wheel_{i + 1}", beta, -1, 0.051, 0.195, 0.0)
            for i, beta in enumerate((30.0, 150.0, 270.0))
        )
        return cls("optiodom-omni3", 12 * 1024, wheels)

    @classmethod
    def preset(cls, name: str) -> Robot:
        """A named preset: ``omr4`` or ``optiodom-omni3``."""
        presets = dict(zip(PRESETS, (cls.nominal_omr4, cls.optiodom_omni3), strict=True))
        if name not in presets:
            raise RobotFileError(
                f"unknown robot preset {name!r}: expected a YAML file or one of {sorted(presets)}"
            )
        return presets[name]()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<robot>") -> Robot:
        """Validate a parsed robot or calibration mapping; errors name the offending field.

        A calibration is validated whole (``std``, ``covariance``, ``fit``, ...), then only its
        robot is kept.
        """
        return Calibration.from_dict(data, source).robot

    @classmethod
    def from_yaml(cls, path: PathLike) -> Robot:
        """Read a robot file or a calibration file (validated whole; the robot part is kept)."""
        return Calibration.from_yaml(path).robot

    # ---------------------------------------------------------------- arrays
    @property
    def n_wheels(self) -> int:
        """Number of wheels n."""
        return len(self.wheels)

    @property
    def wheel_names(self) -> tuple[str, ...]:
        """Joint names in encoder order."""
        return tuple(w.name for w in self.wheels)

    @property
    def beta(self) -> Array:
        """Nominal drive directions in rad, shape (n,)."""
        return np.radians([w.beta_deg for w in self.wheels])

    @property
    def skew(self) -> Array:
        """Skew angles in rad, shape (n,)."""
        return np.radians([w.skew_deg for w in self.wheels])

    @property
    def radius(self) -> Array:
        """Wheel radii in m, shape (n,)."""
        return np.array([w.radius_m for w in self.wheels])

    @property
    def arm(self) -> Array:
        """Arms in m, shape (n,)."""
        return np.array([w.arm_m for w in self.wheels])

    @property
    def encoder_sign(self) -> Array:
        """Encoder signs (+1/-1), shape (n,)."""
        return np.array([float(w.encoder_sign) for w in self.wheels])

    def wheel_matrix(self) -> Array:
        """The wheel matrix W, shape (n, 3): wheel rates in rad/s = W @ (vx, vy, omega)."""
        return kinematics.wheel_matrix(self.beta, self.skew, self.radius, self.arm)

    def params(self, model: str | kinematics.ParamModel = "shared") -> Array:
        """The parameter vector of a model (skews in rad, lengths in m)."""
        m = _model(model, self.n_wheels)
        return m.reduce(self.skew, self.radius, self.arm)

    def with_params(self, model: str | kinematics.ParamModel, p: ArrayLike) -> Robot:
        """A copy with the geometry set from a model's parameter vector."""
        m = _model(model, self.n_wheels)
        alpha, radius, arm = m.expand(p)
        wheels = tuple(
            replace(w, skew_deg=float(np.degrees(a)), radius_m=float(r), arm_m=float(L))
            for w, a, r, L in zip(self.wheels, alpha, radius, arm, strict=True)
        )
        return replace(self, wheels=wheels)

    def with_name(self, name: str) -> Robot:
        """A copy with another name."""
        return replace(self, name=name)

    # ---------------------------------------------------------------- output
    def to_dict(self) -> dict[str, Any]:
        """The robot as a ``omnical-robot/1`` mapping."""
        return {
            "format": ROBOT_FORMAT,
            "name": self.name,
            "ticks_per_rev": plain_number(self.ticks_per_rev),
            "wheels": [_wheel_dict(w) for w in self.wheels],
            "topics": {"joints": self.topics.joints, "pose": self.topics.pose,
                       "imu": self.topics.imu},
        }

    def write(self, path: PathLike) -> None:
        """Write the robot file, whole or not at all."""
        write_yaml(path, self.to_dict())


@dataclass(frozen=True)
class MocapExtrinsic:
    """Pose of the mocap body in the base frame (x, y in m, yaw in deg)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0
    estimated: bool = False


@dataclass(frozen=True)
class NoiseRecord:
    """The odometry noise model a calibration estimated (the file's optional ``noise``).

    Attributes
    ----------
    slip : float or None
        Relative white wheel-rate slip, std per 1 ms step.
    mocap_sigma_mm : float or None
        Ground-truth position noise std per axis, mm.
    mocap_sigma_deg : float or None
        Ground-truth yaw noise std, deg.
    estimated : bool
        False when the values come from flags or defaults.
    wheel_walk : float or None
        Additive wheel-angle random walk, rad/sqrt(s) (absent from files written before it
        existed: no walk, the slip carries all of the wheels' noise).
    stamp_jitter_ms : float or None
        Timing jitter of the ground-truth stamps against the encoders', ms (absent from older
        files: none).
    """

    slip: float | None = None
    mocap_sigma_mm: float | None = None
    mocap_sigma_deg: float | None = None
    estimated: bool = False
    wheel_walk: float | None = None
    stamp_jitter_ms: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The ``noise`` mapping (values that are None are left out)."""
        d: dict[str, Any] = {k: float(v) for k, v in (
            ("slip", self.slip), ("wheel_walk", self.wheel_walk),
            ("mocap_sigma_mm", self.mocap_sigma_mm),
            ("mocap_sigma_deg", self.mocap_sigma_deg),
            ("stamp_jitter_ms", self.stamp_jitter_ms)) if v is not None}
        d["estimated"] = bool(self.estimated)
        return d


@dataclass(frozen=True)
class Calibration:
    """A robot with fitted values, their uncertainty and a fit summary.

    Attributes
    ----------
    robot : Robot
        The robot with fitted geometry.
    model : str
        ``shared`` or ``per-wheel``.
    std : tuple of dict or None
        Per wheel ``{radius_m, arm_m, skew_deg}`` standard deviations (NaN where absent).
    covariance_order : tuple of str
        Parameter names of the covariance rows (skews in deg, lengths in m).
    covariance : ndarray or None, shape (P, P)
    mocap_extrinsic : MocapExtrinsic
    fit : dict
        Estimator, runs, samples, residual RMS and anything else worth keeping.
    noise : NoiseRecord or None
        The odometry noise model, if the file has one.
    """

    robot: Robot
    model: str = "shared"
    std: tuple[dict[str, float], ...] | None = None
    covariance_order: tuple[str, ...] = ()
    covariance: Array | None = None
    mocap_extrinsic: MocapExtrinsic = field(default_factory=MocapExtrinsic)
    fit: dict[str, Any] = field(default_factory=dict)
    noise: NoiseRecord | None = None

    @classmethod
    def from_yaml(cls, path: PathLike) -> Calibration:
        """Read a calibration file (a robot file reads as a calibration without uncertainty).

        Raises
        ------
        RobotFileError
            If the file is missing, unreadable, not safe YAML, or fails validation; the
            message names the field (and the closest known key for an unknown one).
        """
        return cls.from_dict(load_yaml(path), str(path))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<calibration>") -> Calibration:
        """Validate a parsed robot or calibration mapping (every field of the schema)."""
        if not isinstance(data, Mapping):
            raise RobotFileError(f"{source}: expected a YAML mapping with 'format' and 'wheels'")
        robot = _parse_robot(data, source)
        model = data.get("model", "shared")
        if not isinstance(model, str) or model not in kinematics.MODELS:
            raise RobotFileError(f"{source}: field 'model' must be one of "
                                 f"{list(kinematics.MODELS)}, got {quote(model)}")
        cal = cls(robot, model, _parse_std(data["wheels"], source),
                  *_parse_covariance(data.get("covariance"), source),
                  _parse_extrinsic(data.get("mocap_extrinsic"), source),
                  _parse_fit(data.get("fit"), source),
                  _parse_noise(data.get("noise"), source))
        check_uncertainty(cal, source)
        return cal

    def to_dict(self) -> dict[str, Any]:
        """The calibration as a ``omnical-calibration/1`` mapping (also the ``--json`` form)."""
        d = self.robot.to_dict()
        d["format"] = CALIBRATION_FORMAT
        d["model"] = self.model
        if self.std is not None:
            for wd, s in zip(d["wheels"], self.std, strict=True):
                wd["std"] = {k: plain_number(v) for k, v in s.items()}
        e = self.mocap_extrinsic
        d["mocap_extrinsic"] = {"x_m": plain_number(e.x_m), "y_m": plain_number(e.y_m),
                                "yaw_deg": plain_number(e.yaw_deg), "estimated": e.estimated}
        if self.covariance is not None:
            d["covariance"] = {"order": list(self.covariance_order),
                               "matrix": [[plain_number(v) for v in row]
                                          for row in self.covariance]}
        if self.fit:
            d["fit"] = to_json_types(self.fit)
        if self.noise is not None:
            d["noise"] = self.noise.to_dict()
        return d

    def write(self, path: PathLike) -> None:
        """Write the calibration file, whole or not at all."""
        write_yaml(path, self.to_dict())


def load_robot(spec: PathLike) -> Robot:
    """A robot from a YAML path (robot or calibration file) or a preset name.

    Raises
    ------
    RobotFileError
        When the file is missing, unreadable or invalid, naming the field at fault.
    """
    s = str(spec)
    if not os.path.exists(s) and s in PRESETS:
        return Robot.preset(s)
    return Robot.from_yaml(s)


# -------------------------------------------------------------------- helpers
def _model(model: str | kinematics.ParamModel, n: int) -> kinematics.ParamModel:
    if isinstance(model, kinematics.ParamModel):
        return model
    return kinematics.ParamModel.named(model, n)


def _wheel_dict(w: Wheel) -> dict[str, Any]:
    return {"name": w.name, "beta_deg": float(w.beta_deg), "encoder_sign": int(w.encoder_sign),
            "radius_m": float(w.radius_m), "arm_m": float(w.arm_m),
            "skew_deg": float(w.skew_deg)}


def _parse_std(wheels: Sequence[Any], source: str) -> tuple[dict[str, float], ...] | None:
    if not any(isinstance(w, Mapping) and "std" in w for w in wheels):
        return None
    out = []
    for i, w in enumerate(wheels):
        where = f"{source}: wheels[{i}].std"
        s = mapping_field(w.get("std"), where, STD_FIELDS)
        values = {k: float_field(s, k, where, allow_missing=True) for k in STD_FIELDS}
        negative = [k for k, v in values.items() if v < 0]
        if negative:
            raise RobotFileError(f"{where}: field '{negative[0]}' must not be negative")
        out.append(values)
    return tuple(out)


def _parse_covariance(c: Any, source: str) -> tuple[tuple[str, ...], Array | None]:
    where = f"{source}: covariance"
    if c is None:
        return (), None
    c = mapping_field(c, where, COVARIANCE_FIELDS)
    if "order" not in c or "matrix" not in c:
        raise RobotFileError(f"{source}: field 'covariance' needs 'order' and 'matrix'")
    raw = c["order"]
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)) or not all(
            isinstance(x, str) for x in raw):
        raise RobotFileError(f"{where}.order must be a list of parameter names, "
                             f"got {quote(raw)}")
    order = tuple(raw)
    if len(set(order)) != len(order):
        raise RobotFileError(f"{where}.order names a parameter twice: {quote(list(order))}")
    cov = number_matrix(c["matrix"], f"{where}.matrix")
    n = len(order)
    if cov.shape != (n, n) or not np.all(np.isfinite(cov)):
        raise RobotFileError(
            f"{source}: covariance.matrix must be a finite {n}x{n} matrix matching "
            f"covariance.order, got shape {cov.shape}"
        )
    scale = float(np.abs(cov).max(initial=0.0))
    if not np.allclose(cov, cov.T, rtol=1e-6, atol=1e-12 * scale):
        raise RobotFileError(f"{source}: covariance.matrix must be symmetric")
    if n and np.any(np.diag(cov) < 0):
        raise RobotFileError(f"{source}: covariance.matrix has a negative variance on its "
                             "diagonal")
    return order, cov


def _parse_extrinsic(e: Any, source: str) -> MocapExtrinsic:
    where = f"{source}: mocap_extrinsic"
    e = mapping_field(e, where, EXTRINSIC_FIELDS)
    ext = MocapExtrinsic(
        float_field(e, "x_m", where, default=0.0),
        float_field(e, "y_m", where, default=0.0),
        float_field(e, "yaw_deg", where, default=0.0),
        bool_field(e, "estimated", where),
    )
    for key, value, limit in (("x_m", ext.x_m, OFFSET_RANGE_M), ("y_m", ext.y_m, OFFSET_RANGE_M),
                              ("yaw_deg", ext.yaw_deg, ANGLE_RANGE_DEG)):
        if abs(value) > limit:
            raise RobotFileError(f"{where}: field '{key}' must be within +-{limit:g}, "
                                 f"got {value:g}")
    return ext


def _parse_fit(fit: Any, source: str) -> dict[str, Any]:
    if fit is None:
        return {}
    if not isinstance(fit, Mapping):
        raise RobotFileError(f"{source}: field 'fit' must be a mapping (the fit summary), "
                             f"got {quote(fit)}")
    return dict(fit)


def noise_level_problem(key: str, value: Any) -> str | None:
    """Why ``value`` cannot be the noise level ``key`` of a calibration's ``noise`` section.

    The one rule for a noise level, whether it comes from a file or from a flag (``odom
    --slip``, ``calibrate --slip`` ...): a finite number >= 0 and at most ``NOISE_MAX[key]``.

    Parameters
    ----------
    key : str
        ``slip`` (relative, per 1 ms), ``mocap_sigma_mm`` (mm) or ``mocap_sigma_deg`` (deg).
    value : object

    Returns
    -------
    str or None
        ``must be a non-negative number`` or ``must be at most <bound>``; None when it is fine.
    """
    if not is_number(value):
        return "must be a non-negative number"
    try:
        x = float(value)
    except OverflowError:  # an int beyond float range
        x = math.inf
    if not (math.isfinite(x) and x >= 0):
        return "must be a non-negative number"
    if x > NOISE_MAX[key]:
        return f"must be at most {NOISE_MAX[key]:g}"
    return None


def _parse_noise(noise: Any, source: str) -> NoiseRecord | None:
    if noise is None:
        return None
    n = mapping_field(noise, f"{source}: noise", NOISE_FIELDS)
    values: dict[str, float | None] = {}
    for key in NOISE_FIELDS[:5]:
        v = n.get(key)
        problem = None if v is None else noise_level_problem(key, v)
        if problem:
            raise RobotFileError(f"{source}: field 'noise.{key}' {problem}, got {quote(v)}")
        values[key] = None if v is None else float(v)
    return NoiseRecord(values["slip"], values["mocap_sigma_mm"], values["mocap_sigma_deg"],
                       bool_field(n, "estimated", f"{source}: noise"), values["wheel_walk"],
                       values["stamp_jitter_ms"])


def _parse_robot(data: Mapping[str, Any], source: str) -> Robot:
    check_fields(data, TOP_FIELDS, source)
    fmt = data.get("format")
    if fmt not in (ROBOT_FORMAT, CALIBRATION_FORMAT):
        raise RobotFileError(
            f"{source}: field 'format' must be '{ROBOT_FORMAT}' or '{CALIBRATION_FORMAT}', "
            f"got {quote(fmt)}"
        )
    name = name_field(data["name"], source) if "name" in data else Path(source).stem
    if "ticks_per_rev" in data:
        tpr = float_field(data, "ticks_per_rev", source)
    elif all(k in data for k in ("encoder_cpr", "quadrature", "gear_ratio")):
        tpr = (float_field(data, "encoder_cpr", source) * float_field(data, "quadrature", source)
               * float_field(data, "gear_ratio", source))
    else:
        raise RobotFileError(
            f"{source}: missing field 'ticks_per_rev' (or all of encoder_cpr, quadrature, "
            "gear_ratio)"
        )
    if not (tpr > 0 and math.isfinite(tpr)):
        raise RobotFileError(f"{source}: field 'ticks_per_rev' must be positive, got {tpr:g}")
    lo, hi = TICKS_PER_REV_RANGE
    if not lo <= tpr <= hi:
        raise RobotFileError(f"{source}: field 'ticks_per_rev' must be between {lo:g} and "
                             f"{hi:g} ticks per wheel revolution, got {tpr:g}")
    raw = data.get("wheels")
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)):
        raise RobotFileError(f"{source}: field 'wheels' must be a list of wheel entries")
    if len(raw) < 3:
        raise RobotFileError(f"{source}: field 'wheels' needs at least 3 wheels, got {len(raw)}")
    wheels = []
    for i, w in enumerate(raw):
        where = f"{source}: wheels[{i}]"
        if not isinstance(w, Mapping):
            raise RobotFileError(f"{where} must be a mapping, got {quote(w)}")
        check_fields(w, WHEEL_FIELDS, where)
        if "name" not in w:
            raise RobotFileError(f"{where}: missing field 'name'")
        sign = w.get("encoder_sign", 1)
        if not is_number(sign) or sign not in (1, -1):
            raise RobotFileError(f"{where}: field 'encoder_sign' must be 1 or -1, "
                                 f"got {quote(sign)}")
        wheel = Wheel(
            name=name_field(w["name"], where),
            beta_deg=float_field(w, "beta_deg", where),
            encoder_sign=int(sign),
            radius_m=float_field(w, "radius_m", where),
            arm_m=float_field(w, "arm_m", where),
            skew_deg=float_field(w, "skew_deg", where, default=0.0),
        )
        if wheel.radius_m <= 0 or wheel.arm_m <= 0:
            raise RobotFileError(f"{where}: fields 'radius_m' and 'arm_m' must be positive")
        lo, hi = LENGTH_RANGE_M
        for key, value in (("radius_m", wheel.radius_m), ("arm_m", wheel.arm_m)):
            if not lo <= value <= hi:
                raise RobotFileError(f"{where}: field '{key}' must be between {lo:g} and "
                                     f"{hi:g} m, got {value:g}")
        if abs(wheel.beta_deg) > ANGLE_RANGE_DEG:
            raise RobotFileError(f"{where}: field 'beta_deg' must be within +-{ANGLE_RANGE_DEG:g}"
                                 f" deg, got {wheel.beta_deg:g}")
        if abs(wheel.skew_deg) >= 45:
            raise RobotFileError(f"{where}: field 'skew_deg' must be within +-45 deg")
        wheels.append(wheel)
    names = [w.name for w in wheels]
    if len(set(names)) != len(names):
        raise RobotFileError(f"{source}: wheel names must be unique, got {quote(names)}")
    topics_raw = data.get("topics", {}) or {}
    if not isinstance(topics_raw, Mapping):
        raise RobotFileError(f"{source}: field 'topics' must be a mapping")
    unknown = [k for k in topics_raw if k not in DEFAULT_TOPICS]
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), list(DEFAULT_TOPICS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise RobotFileError(f"{source}: unknown topics {quote(unknown)}; expected "
                             f"{sorted(DEFAULT_TOPICS)}{hint}")
    for k, v in topics_raw.items():
        if not isinstance(v, str) or not v.strip():
            raise RobotFileError(f"{source}: topics.{k} must be a topic name, got {quote(v)}")
    topics = Topics(**{k: str(v) for k, v in topics_raw.items()})
    robot = Robot(name, tpr, tuple(wheels), topics)
    cond = direction_condition(robot)
    if not cond < MAX_DIRECTION_CONDITION:
        raise RobotFileError(
            f"{source}: the wheel directions are degenerate (condition number {cond:.3g} of the "
            f"wheel matrix in natural units, at most {MAX_DIRECTION_CONDITION:g}): two wheels "
            "drive along one line, or all wheels point one way"
        )
    return robot
