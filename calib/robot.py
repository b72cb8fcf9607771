"""Robot and calibration files (CONVENTIONS section 2): values, validation, YAML I/O, presets.

A :class:`Robot` holds what the kinematic model needs: per-wheel drive direction, encoder sign,
radius, arm and skew, and the tick resolution. A :class:`Calibration` is a robot with fitted
values plus their uncertainty and fit summary; every reader of robot files also takes a
calibration file (:func:`load_robot`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike

from calib import kinematics
from calib._files import atomic_write
from calib._json import to_json_types
from calib._typing import Array, PathLike
from calib.errors import RobotFileError

ROBOT_FORMAT = "omnical-robot/1"
CALIBRATION_FORMAT = "omnical-calibration/1"
DEFAULT_TOPICS = {"joints": "/joint_states", "pose": "/mocap/pose", "imu": "/imu"}
#: Names of the built-in robots (:meth:`Robot.preset`).
PRESETS = ("omr4", "optiodom-omni3")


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
        """Validate a parsed robot or calibration mapping; errors name the offending field."""
        return _parse_robot(data, source)

    @classmethod
    def from_yaml(cls, path: PathLike) -> Robot:
        """Read a robot file or a calibration file (only the robot part is kept)."""
        return cls.from_dict(_read_yaml(path), str(path))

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
            "ticks_per_rev": _num(self.ticks_per_rev),
            "wheels": [_wheel_dict(w) for w in self.wheels],
            "topics": {"joints": self.topics.joints, "pose": self.topics.pose,
                       "imu": self.topics.imu},
        }

    def write(self, path: PathLike) -> None:
        """Write the robot file, whole or not at all."""
        _write_yaml(path, self.to_dict())


@dataclass(frozen=True)
class MocapExtrinsic:
    """Pose of the mocap body in the base frame (x, y in m, yaw in deg)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0
    estimated: bool = False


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
        Per wheel ``{radius_m, arm_m, skew_deg}`` standard deviations.
    covariance_order : tuple of str
        Parameter names of the covariance rows (skews in deg, lengths in m).
    covariance : ndarray or None, shape (P, P)
    mocap_extrinsic : MocapExtrinsic
    fit : dict
        Estimator, runs, samples, residual RMS and anything else worth keeping.
    """

    robot: Robot
    model: str = "shared"
    std: tuple[dict[str, float], ...] | None = None
    covariance_order: tuple[str, ...] = ()
    covariance: Array | None = None
    mocap_extrinsic: MocapExtrinsic = field(default_factory=MocapExtrinsic)
    fit: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_yaml(cls, path: PathLike) -> Calibration:
        """Read a calibration file (a robot file reads as a calibration without uncertainty)."""
        data = _read_yaml(path)
        return cls.from_dict(data, str(path))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str = "<calibration>") -> Calibration:
        """Validate a parsed calibration mapping."""
        robot = _parse_robot(data, source)
        model = data.get("model", "shared")
        if model not in kinematics.MODELS:
            raise RobotFileError(f"{source}: field 'model' must be one of {kinematics.MODELS}")
        std = None
        if any("std" in w for w in data["wheels"]):
            std = tuple(
                {k: _float(w.get("std", {}), k, f"{source}: wheels[{i}].std", allow_missing=True)
                 for k in ("radius_m", "arm_m", "skew_deg")}
                for i, w in enumerate(data["wheels"])
            )
        order: tuple[str, ...] = ()
        cov = None
        if "covariance" in data:
            c = data["covariance"]
            if not isinstance(c, Mapping) or "order" not in c or "matrix" not in c:
                raise RobotFileError(f"{source}: field 'covariance' needs 'order' and 'matrix'")
            order = tuple(str(x) for x in c["order"])
            try:
                cov = np.asarray(c["matrix"], dtype=float)
            except (TypeError, ValueError) as exc:
                raise RobotFileError(f"{source}: covariance.matrix is not numeric") from exc
            if cov.shape != (len(order), len(order)) or not np.all(np.isfinite(cov)):
                raise RobotFileError(
                    f"{source}: covariance.matrix must be a finite {len(order)}x{len(order)} "
                    f"matrix matching covariance.order, got shape {cov.shape}"
                )
        ext = MocapExtrinsic()
        if "mocap_extrinsic" in data:
            e = data["mocap_extrinsic"]
            where = f"{source}: mocap_extrinsic"
            if not isinstance(e, Mapping):
                raise RobotFileError(f"{where} must be a mapping")
            ext = MocapExtrinsic(
                _float(e, "x_m", where, default=0.0),
                _float(e, "y_m", where, default=0.0),
                _float(e, "yaw_deg", where, default=0.0),
                bool(e.get("estimated", False)),
            )
        fit = dict(data.get("fit", {}) or {})
        return cls(robot, model, std, order, cov, ext, fit)

    def to_dict(self) -> dict[str, Any]:
        """The calibration as a ``omnical-calibration/1`` mapping (also the ``--json`` form)."""
        d = self.robot.to_dict()
        d["format"] = CALIBRATION_FORMAT
        d["model"] = self.model
        if self.std is not None:
            for wd, s in zip(d["wheels"], self.std, strict=True):
                wd["std"] = {k: _num(v) for k, v in s.items()}
        e = self.mocap_extrinsic
        d["mocap_extrinsic"] = {"x_m": _num(e.x_m), "y_m": _num(e.y_m),
                                "yaw_deg": _num(e.yaw_deg), "estimated": e.estimated}
        if self.covariance is not None:
            d["covariance"] = {"order": list(self.covariance_order),
                               "matrix": [[_num(v) for v in row] for row in self.covariance]}
        if self.fit:
            d["fit"] = to_json_types(self.fit)
        return d

    def write(self, path: PathLike) -> None:
        """Write the calibration file, whole or not at all."""
        _write_yaml(path, self.to_dict())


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


def _num(v: Any) -> Any:
    """A plain Python number for YAML (ints stay ints)."""
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    f = float(v)
    return f


def _wheel_dict(w: Wheel) -> dict[str, Any]:
    return {"name": w.name, "beta_deg": float(w.beta_deg), "encoder_sign": int(w.encoder_sign),
            "radius_m": float(w.radius_m), "arm_m": float(w.arm_m),
            "skew_deg": float(w.skew_deg)}


def _read_yaml(path: PathLike) -> Mapping[str, Any]:
    p = Path(path)
    if not p.is_file():
        raise RobotFileError(f"{p}: no such robot file")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise RobotFileError(f"{p}: cannot read robot file ({exc})") from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise RobotFileError(f"{p}: not valid YAML{where}") from exc
    if not isinstance(data, Mapping):
        raise RobotFileError(f"{p}: expected a YAML mapping with 'format' and 'wheels'")
    return data


def _write_yaml(path: PathLike, data: Mapping[str, Any]) -> None:
    with atomic_write(path) as fh:
        yaml.safe_dump(to_json_types(data), fh, sort_keys=False, default_flow_style=None, width=100)


def _float(d: Mapping[str, Any], key: str, where: str, *, default: float | None = None,
           allow_missing: bool = False) -> float:
    if key not in d:
        if default is not None:
            return default
        if allow_missing:
            return math.nan
        raise RobotFileError(f"{where}: missing field '{key}'")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise RobotFileError(f"{where}: field '{key}' must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise RobotFileError(f"{where}: field '{key}' must be finite, got {v!r}")
    return float(v)


def _parse_robot(data: Mapping[str, Any], source: str) -> Robot:
    fmt = data.get("format")
    if fmt not in (ROBOT_FORMAT, CALIBRATION_FORMAT):
        raise RobotFileError(
            f"{source}: field 'format' must be '{ROBOT_FORMAT}' or '{CALIBRATION_FORMAT}', "
            f"got {fmt!r}"
        )
    name = str(data.get("name", Path(source).stem))
    if "ticks_per_rev" in data:
        tpr = _float(data, "ticks_per_rev", source)
    elif all(k in data for k in ("encoder_cpr", "quadrature", "gear_ratio")):
        tpr = (_float(data, "encoder_cpr", source) * _float(data, "quadrature", source)
               * _float(data, "gear_ratio", source))
    else:
        raise RobotFileError(
            f"{source}: missing field 'ticks_per_rev' (or all of encoder_cpr, quadrature, "
            "gear_ratio)"
        )
    if tpr <= 0:
        raise RobotFileError(f"{source}: field 'ticks_per_rev' must be positive, got {tpr}")
    raw = data.get("wheels")
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)):
        raise RobotFileError(f"{source}: field 'wheels' must be a list of wheel entries")
    if len(raw) < 3:
        raise RobotFileError(f"{source}: field 'wheels' needs at least 3 wheels, got {len(raw)}")
    wheels = []
    for i, w in enumerate(raw):
        where = f"{source}: wheels[{i}]"
        if not isinstance(w, Mapping):
            raise RobotFileError(f"{where} must be a mapping")
        if "name" not in w:
            raise RobotFileError(f"{where}: missing field 'name'")
        sign = w.get("encoder_sign", 1)
        if sign not in (1, -1):
            raise RobotFileError(f"{where}: field 'encoder_sign' must be 1 or -1, got {sign!r}")
        wheel = Wheel(
            name=str(w["name"]),
            beta_deg=_float(w, "beta_deg", where),
            encoder_sign=int(sign),
            radius_m=_float(w, "radius_m", where),
            arm_m=_float(w, "arm_m", where),
            skew_deg=_float(w, "skew_deg", where, default=0.0),
        )
        if wheel.radius_m <= 0 or wheel.arm_m <= 0:
            raise RobotFileError(f"{where}: fields 'radius_m' and 'arm_m' must be positive")
        if abs(wheel.skew_deg) >= 45:
            raise RobotFileError(f"{where}: field 'skew_deg' must be within +-45 deg")
        wheels.append(wheel)
    names = [w.name for w in wheels]
    if len(set(names)) != len(names):
        raise RobotFileError(f"{source}: wheel names must be unique, got {names}")
    topics_raw = data.get("topics", {}) or {}
    if not isinstance(topics_raw, Mapping):
        raise RobotFileError(f"{source}: field 'topics' must be a mapping")
    unknown = set(topics_raw) - set(DEFAULT_TOPICS)
    if unknown:
        raise RobotFileError(f"{source}: unknown topics {sorted(unknown)}; expected "
                             f"{sorted(DEFAULT_TOPICS)}")
    topics = Topics(**{k: str(v) for k, v in topics_raw.items()})
    robot = Robot(name, tpr, tuple(wheels), topics)
    if abs(np.linalg.det(robot.wheel_matrix().T @ robot.wheel_matrix())) < 1e-12:
        raise RobotFileError(f"{source}: the wheel directions are degenerate (singular matrix)")
    return robot
