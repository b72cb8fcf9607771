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
import re
import reprlib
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

#: Largest robot or calibration file read (bytes) and largest document once YAML aliases are
#: expanded (nodes): a calibration has a few hundred nodes, an alias bomb billions.
MAX_YAML_BYTES = 16 * 2**20
MAX_YAML_NODES = 200_000
#: Longest quotation of file content in an error message (characters).
MAX_QUOTE = 60

#: Ranges a robot file's values must lie in: far beyond any real robot, but where the model's
#: arithmetic cannot overflow (a radius of 1e-300 m or an arm of 1e308 m is a typing mistake).
LENGTH_RANGE_M = (1e-6, 1e3)
TICKS_PER_REV_RANGE = (1.0, 1e12)
ANGLE_RANGE_DEG = 360.0
OFFSET_RANGE_M = 1e3
NOISE_MAX = {"slip": 10.0, "mocap_sigma_mm": 1e4, "mocap_sigma_deg": 360.0, "wheel_walk": 10.0,
             "stamp_jitter_ms": 1e3}
#: Largest standard deviation of a skew (deg) a calibration may state, in ``std`` or on the
#: diagonal of ``covariance``: skews are confined to +-45 deg, so a larger one says that nothing
#: is known of the skew. A radius or an arm may not have a standard deviation above its value.
MAX_SKEW_STD_DEG = 45.0

#: Condition number of the wheel directions in natural units (:func:`direction_condition`)
#: from which a robot counts as degenerate.
MAX_DIRECTION_CONDITION = 1e6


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
                                 f"{list(kinematics.MODELS)}, got {_quote(model)}")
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
                wd["std"] = {k: _num(v) for k, v in s.items()}
        e = self.mocap_extrinsic
        d["mocap_extrinsic"] = {"x_m": _num(e.x_m), "y_m": _num(e.y_m),
                                "yaw_deg": _num(e.yaw_deg), "estimated": e.estimated}
        if self.covariance is not None:
            d["covariance"] = {"order": list(self.covariance_order),
                               "matrix": [[_num(v) for v in row] for row in self.covariance]}
        if self.fit:
            d["fit"] = to_json_types(self.fit)
        if self.noise is not None:
            d["noise"] = self.noise.to_dict()
        return d

    def write(self, path: PathLike) -> None:
        """Write the calibration file, whole or not at all."""
        _write_yaml(path, self.to_dict())


def check_uncertainty(calibration: Calibration, source: str = "<calibration>") -> None:
    """Refuse standard deviations larger than the values they describe.

    A radius or arm whose standard deviation (in ``std`` or from the diagonal of
    ``covariance``) exceeds the radius or arm itself, or a skew whose standard deviation
    exceeds :data:`MAX_SKEW_STD_DEG`, is not an uncertainty but a broken file (a covariance
    scaled by 1e8 makes a 40 mm wheel's radius uncertain by 57 mm). Covariance entries other
    than the model's ``skew_i``, ``radius[_i]`` and ``arm[_i]`` are not checked here.

    Parameters
    ----------
    calibration : Calibration
    source : str
        The file, for the message.

    Raises
    ------
    RobotFileError
        Naming the first entry at fault, its standard deviation and its bound (units m, deg).
    """
    robot = calibration.robot
    bounds = {"radius_m": robot.radius, "arm_m": robot.arm}
    for i, s in enumerate(calibration.std or ()):
        for key, sd in s.items():
            if math.isnan(sd):  # absent from the file
                continue
            what = f"{source}: wheels[{i}].std: field '{key}' is {sd:g}"
            problem = _std_problem(key, sd, float(bounds[key][i]) if key in bounds else None)
            if problem:
                raise RobotFileError(f"{what} {problem}")
    if calibration.covariance is None:
        return
    diag = np.diag(calibration.covariance)
    n = robot.n_wheels
    for name, var in zip(calibration.covariance_order, diag, strict=True):
        m = re.fullmatch(r"(skew|radius|arm)(?:_([1-9][0-9]*))?", name)
        if m is None or (m.group(2) is not None and int(m.group(2)) > n):
            continue
        key = {"skew": "skew_deg", "radius": "radius_m", "arm": "arm_m"}[m.group(1)]
        value = None
        if key in bounds:
            b = bounds[key]
            value = float(b.min() if m.group(2) is None else b[int(m.group(2)) - 1])
        sd = math.sqrt(float(var)) if var >= 0 else math.nan
        problem = _std_problem(key, sd, value)
        if problem:
            raise RobotFileError(f"{source}: covariance entry '{name}' has a standard "
                                 f"deviation of {sd:.3g} {problem}")


def _std_problem(key: str, sd: float, value: float | None) -> str | None:
    """Why ``sd`` (m or deg) cannot be the std of the wheel field ``key``, or None."""
    if key == "skew_deg":
        return (None if sd <= MAX_SKEW_STD_DEG
                else f"deg, more than the {MAX_SKEW_STD_DEG:g} deg a calibrated skew may have")
    what = key.removesuffix("_m")
    assert value is not None
    return None if sd <= value else f"m, more than the {what} itself ({value:g} m)"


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


def direction_condition(robot: Robot) -> float:
    """Condition number of the robot's wheel matrix in natural units.

    Row ``i`` is ``(cos(beta_i - alpha_i), sin(beta_i - alpha_i), cos(alpha_i) L_i / L)`` with
    ``L`` the mean arm: the wheel matrix with each row multiplied by its radius and the spin
    column divided by the mean arm, so the number depends on the directions alone, not on the
    size of the robot (a radius of 400 m and one of 1e-300 m give the same number).

    Returns
    -------
    float
        ``s_max / s_min`` of that (n, 3) matrix; infinite when it has rank below 3.
    """
    phi = robot.beta - robot.skew
    arm = robot.arm
    m = np.column_stack([np.cos(phi), np.sin(phi), np.cos(robot.skew) * arm / arm.mean()])
    sv = np.linalg.svd(m, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf


# -------------------------------------------------------------------- YAML
class _Loader(yaml.SafeLoader):
    """PyYAML's SafeLoader with three changes for robot and calibration files.

    - Numbers with an exponent and no dot (``4e-2``, ``2.8e4``, ``1E5``) are floats, as in YAML
      1.2 (PyYAML follows YAML 1.1, which reads them as strings).
    - A key given twice in one mapping is an error (YAML says keys are unique; PyYAML keeps the
      last one silently).
    - A document larger than :data:`MAX_YAML_NODES` nodes once its aliases are expanded (an
      "alias bomb"), or one with a recursive alias, is refused before it is constructed.
    """

    def construct_document(self, node: yaml.Node) -> Any:
        _check_expanded_size(node)
        return super().construct_document(node)

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        if isinstance(node, yaml.MappingNode):
            seen: dict[tuple[str, str], Any] = {}
            for key, _value in node.value:
                if isinstance(key, yaml.ScalarNode) and key.tag != "tag:yaml.org,2002:merge":
                    ident = (key.tag, key.value)
                    if ident in seen:
                        raise yaml.constructor.ConstructorError(
                            None, None, f"duplicate key {_quote(key.value)}", key.start_mark)
                    seen[ident] = key
        return super().construct_mapping(node, deep=deep)


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9][0-9_]*)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)


class _TooLarge(yaml.YAMLError):
    """A document beyond :data:`MAX_YAML_NODES` nodes, or with a recursive alias."""


def _check_expanded_size(root: yaml.Node) -> None:
    """Count the nodes of ``root`` with every alias expanded; stop at the limit."""
    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, done = stack.pop()
        key = id(node)
        if done:
            active.discard(key)
            total = 1 + sum(size[id(c)] for c in _children(node))
            if total > MAX_YAML_NODES:
                raise _TooLarge(f"the document expands to more than {MAX_YAML_NODES} nodes "
                                "(YAML aliases); refusing to read it")
            size[key] = total
            continue
        if key in size:
            continue
        if key in active:
            raise _TooLarge("a YAML alias refers to a node that contains it (recursive data)")
        active.add(key)
        stack.append((node, True))
        stack.extend((c, False) for c in _children(node) if id(c) not in size)


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def load_yaml(path: PathLike, what: str = "robot file") -> Any:
    """Parse a YAML file the way every robot and calibration file is read.

    Safe YAML only (no tags that build objects), YAML 1.2 exponent floats, unique keys, at most
    :data:`MAX_YAML_BYTES` bytes and :data:`MAX_YAML_NODES` nodes with aliases expanded; a UTF-8
    byte-order mark is skipped.

    Parameters
    ----------
    path : path-like
    what : str
        What the file is, for messages (``"robot file"``).

    Returns
    -------
    Any
        The document.

    Raises
    ------
    RobotFileError
        If the file is missing, unreadable, too large or not valid YAML; the message says where.
    """
    p = Path(path)
    if not p.is_file():
        raise RobotFileError(f"{p}: no such {what}" if not p.exists()
                             else f"{p}: is a folder; expected a {what}")
    try:
        if p.stat().st_size > MAX_YAML_BYTES:
            raise RobotFileError(f"{p}: {p.stat().st_size} bytes; a {what} has at most "
                                 f"{MAX_YAML_BYTES} bytes")
        text = p.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise RobotFileError(f"{p}: cannot read {what}: not UTF-8 text ({exc.reason})") from None
    except OSError as exc:
        raise RobotFileError(f"{p}: cannot read {what} ({exc.strerror or exc})") from exc
    try:
        return yaml.load(text, Loader=_Loader)  # _Loader is a SafeLoader: no object tags
    except _TooLarge as exc:
        raise RobotFileError(f"{p}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        why = f" ({_clip(str(problem))})" if problem else ""
        raise RobotFileError(f"{p}: not valid YAML{where}{why}") from None
    except RecursionError:
        raise RobotFileError(f"{p}: not valid YAML (nested too deeply)") from None
    except (ValueError, TypeError, AttributeError, OverflowError) as exc:
        # A value whose explicit tag it does not fit (``!!int 1.5``, ``!!float x``).
        raise RobotFileError(f"{p}: not valid YAML (a tagged value: {_clip(str(exc))})") \
            from None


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


def _write_yaml(path: PathLike, data: Mapping[str, Any]) -> None:
    with atomic_write(path) as fh:
        yaml.safe_dump(to_json_types(data), fh, sort_keys=False, default_flow_style=None, width=100)


_REPR = reprlib.Repr()
_REPR.maxstring = _REPR.maxother = MAX_QUOTE
_REPR.maxlist = _REPR.maxdict = _REPR.maxtuple = _REPR.maxset = 4
_REPR.maxlevel = 2


def _clip(text: str) -> str:
    return text if len(text) <= MAX_QUOTE else text[: MAX_QUOTE - 3] + "..."


def _quote(v: Any) -> str:
    """``repr(v)`` for a message, at most :data:`MAX_QUOTE` characters whatever ``v`` holds."""
    return _clip(_REPR.repr(v))


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_fields(d: Mapping[Any, Any], allowed: Sequence[str], where: str) -> None:
    """Every key of ``d`` is one of ``allowed``; an unknown one is named with its closest."""
    for key in d:
        if isinstance(key, str) and key in allowed:
            continue
        close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
        hint = (f"did you mean {close[0]!r}?" if close
                else f"expected one of {', '.join(allowed)}")
        raise RobotFileError(f"{where}: unknown field {_quote(key)}; {hint}")


def _mapping(v: Any, where: str, fields: Sequence[str]) -> Mapping[str, Any]:
    """``v`` as a mapping whose keys are all in ``fields`` (None counts as empty)."""
    if v is None:
        return {}
    if not isinstance(v, Mapping):
        raise RobotFileError(f"{where} must be a mapping of {', '.join(fields)}, got {_quote(v)}")
    _check_fields(v, fields, where)
    return v


def _float(d: Mapping[str, Any], key: str, where: str, *, default: float | None = None,
           allow_missing: bool = False) -> float:
    if key not in d or (d[key] is None and (default is not None or allow_missing)):
        if default is not None:
            return default
        if allow_missing:
            return math.nan
        raise RobotFileError(f"{where}: missing field '{key}'")
    v = d[key]
    if not _is_number(v):
        raise RobotFileError(f"{where}: field '{key}' must be a number, got {_quote(v)}")
    try:
        x = float(v)
    except OverflowError:
        x = math.inf
    if not math.isfinite(x):
        raise RobotFileError(f"{where}: field '{key}' must be finite, got {_quote(v)}")
    return x


def _bool(d: Mapping[str, Any], key: str, where: str) -> bool:
    v = d.get(key, False)
    if not isinstance(v, bool):
        raise RobotFileError(f"{where}: field '{key}' must be true or false, got {_quote(v)}")
    return v


def _scalar_name(v: Any, where: str) -> str:
    if isinstance(v, bool) or not isinstance(v, (str, int, float)):
        raise RobotFileError(f"{where}: field 'name' must be a string, got {_quote(v)}")
    text = str(v)
    if not text.strip():
        raise RobotFileError(f"{where}: field 'name' must not be empty")
    return text


def _parse_std(wheels: Sequence[Any], source: str) -> tuple[dict[str, float], ...] | None:
    if not any(isinstance(w, Mapping) and "std" in w for w in wheels):
        return None
    out = []
    for i, w in enumerate(wheels):
        where = f"{source}: wheels[{i}].std"
        s = _mapping(w.get("std"), where, STD_FIELDS)
        values = {k: _float(s, k, where, allow_missing=True) for k in STD_FIELDS}
        negative = [k for k, v in values.items() if v < 0]
        if negative:
            raise RobotFileError(f"{where}: field '{negative[0]}' must not be negative")
        out.append(values)
    return tuple(out)


def _number_matrix(rows: Any, where: str) -> Array:
    if not isinstance(rows, Sequence) or isinstance(rows, (str, bytes)) or not all(
            isinstance(r, Sequence) and not isinstance(r, (str, bytes)) for r in rows):
        raise RobotFileError(f"{where} must be a list of rows of numbers, got {_quote(rows)}")
    bad = [v for r in rows for v in r if not _is_number(v)]
    if bad:
        raise RobotFileError(f"{where} must hold numbers only, got {_quote(bad[0])}")
    if len({len(r) for r in rows}) > 1:
        raise RobotFileError(f"{where}: rows of different lengths")
    if not rows:
        return np.zeros((0, 0))
    try:
        return np.array(rows, dtype=float).reshape(len(rows), -1)
    except OverflowError:
        raise RobotFileError(f"{where} must hold finite numbers") from None


def _parse_covariance(c: Any, source: str) -> tuple[tuple[str, ...], Array | None]:
    where = f"{source}: covariance"
    if c is None:
        return (), None
    c = _mapping(c, where, COVARIANCE_FIELDS)
    if "order" not in c or "matrix" not in c:
        raise RobotFileError(f"{source}: field 'covariance' needs 'order' and 'matrix'")
    raw = c["order"]
    if not isinstance(raw, Sequence) or isinstance(raw, (str, bytes)) or not all(
            isinstance(x, str) for x in raw):
        raise RobotFileError(f"{where}.order must be a list of parameter names, "
                             f"got {_quote(raw)}")
    order = tuple(raw)
    if len(set(order)) != len(order):
        raise RobotFileError(f"{where}.order names a parameter twice: {_quote(list(order))}")
    cov = _number_matrix(c["matrix"], f"{where}.matrix")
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
    e = _mapping(e, where, EXTRINSIC_FIELDS)
    ext = MocapExtrinsic(
        _float(e, "x_m", where, default=0.0),
        _float(e, "y_m", where, default=0.0),
        _float(e, "yaw_deg", where, default=0.0),
        _bool(e, "estimated", where),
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
                             f"got {_quote(fit)}")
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
    if not _is_number(value):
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
    n = _mapping(noise, f"{source}: noise", NOISE_FIELDS)
    values: dict[str, float | None] = {}
    for key in NOISE_FIELDS[:5]:
        v = n.get(key)
        problem = None if v is None else noise_level_problem(key, v)
        if problem:
            raise RobotFileError(f"{source}: field 'noise.{key}' {problem}, got {_quote(v)}")
        values[key] = None if v is None else float(v)
    return NoiseRecord(values["slip"], values["mocap_sigma_mm"], values["mocap_sigma_deg"],
                       _bool(n, "estimated", f"{source}: noise"), values["wheel_walk"],
                       values["stamp_jitter_ms"])


def _parse_robot(data: Mapping[str, Any], source: str) -> Robot:
    _check_fields(data, TOP_FIELDS, source)
    fmt = data.get("format")
    if fmt not in (ROBOT_FORMAT, CALIBRATION_FORMAT):
        raise RobotFileError(
            f"{source}: field 'format' must be '{ROBOT_FORMAT}' or '{CALIBRATION_FORMAT}', "
            f"got {_quote(fmt)}"
        )
    name = _scalar_name(data["name"], source) if "name" in data else Path(source).stem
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
            raise RobotFileError(f"{where} must be a mapping, got {_quote(w)}")
        _check_fields(w, WHEEL_FIELDS, where)
        if "name" not in w:
            raise RobotFileError(f"{where}: missing field 'name'")
        sign = w.get("encoder_sign", 1)
        if not _is_number(sign) or sign not in (1, -1):
            raise RobotFileError(f"{where}: field 'encoder_sign' must be 1 or -1, "
                                 f"got {_quote(sign)}")
        wheel = Wheel(
            name=_scalar_name(w["name"], where),
            beta_deg=_float(w, "beta_deg", where),
            encoder_sign=int(sign),
            radius_m=_float(w, "radius_m", where),
            arm_m=_float(w, "arm_m", where),
            skew_deg=_float(w, "skew_deg", where, default=0.0),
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
        raise RobotFileError(f"{source}: wheel names must be unique, got {_quote(names)}")
    topics_raw = data.get("topics", {}) or {}
    if not isinstance(topics_raw, Mapping):
        raise RobotFileError(f"{source}: field 'topics' must be a mapping")
    unknown = [k for k in topics_raw if k not in DEFAULT_TOPICS]
    if unknown:
        close = difflib.get_close_matches(str(unknown[0]), list(DEFAULT_TOPICS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise RobotFileError(f"{source}: unknown topics {_quote(unknown)}; expected "
                             f"{sorted(DEFAULT_TOPICS)}{hint}")
    for k, v in topics_raw.items():
        if not isinstance(v, str) or not v.strip():
            raise RobotFileError(f"{source}: topics.{k} must be a topic name, got {_quote(v)}")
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
