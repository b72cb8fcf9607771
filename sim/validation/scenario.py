"""Scenarios of ``omnical validate`` (:class:`Scenario`): bundled by name from
``sim/scenarios/*.yaml`` or read from a YAML file, with an optional sweep."""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from calib.errors import InputError, RobotFileError
from calib.estimate import NoiseModel
from calib.types import (
    ESTIMATOR_NAMES,
    MODEL_NAMES,
    EstimatorName,
    ModelName,
    PathLike,
)
from calib.yaml_fields import load_yaml
from sim.trajectories import TRAJECTORY_NAMES

# ============================================================================ Monte Carlo
# ``omnical validate``: a batch of random robots drawn from a named scenario, each simulated,
# calibrated with both models, bounded, dead-reckoned and filtered on a held-out run.

#: Where the named scenario files live (package data).
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"
#: What a sweep may vary, and the scenario field each name sets.
SWEEP_PARAMETERS = {"run_length": "duration_s", "mocap_noise": "mocap_noise_mm",
                    "slip": "slip_sigma", "skew_size": "skew_max_deg"}
#: Units of the swept values, for plots and tables.
SWEEP_UNITS = {"run_length": "s", "mocap_noise": "mm", "slip": "relative",
               "skew_size": "deg"}
#: Robots the odometry rows are computed for, in order.
ODOMETRY_ROBOTS = ("nominal", "shared", "per_wheel", "true")
#: Quantile of the two-sided 95 % interval of a normal estimate.
Z95 = 1.959963984540054


@dataclass(frozen=True)
class Scenario:
    """A Monte Carlo scenario: how robots are drawn, simulated and calibrated.

    Attributes
    ----------
    name : str
    description : str
    duration_s : float
        Length of the calibration run, s.
    trajectory : str
        Commanded motion of the calibration run (:data:`sim.trajectories.TRAJECTORY_NAMES`).
    held_out_s : float
        Length of the held-out run the odometry is evaluated on, s.
    held_out_trajectory : str
    truth_model : {"shared", "per-wheel"}
        ``shared``: one true radius and one arm per robot (both models can then be unbiased);
        ``per-wheel``: each wheel its own (only the per-wheel model is then estimated).
    skew_max_deg : float
        True skews are nominal + U(-skew_max_deg, +skew_max_deg), deg.
    radius_frac, arm_frac : float
        Relative half-widths of the true radius and arm scatter.
    marker_offset_mm, marker_yaw_deg : float
        Half-widths of the true mocap marker offset (mm, x and y) and yaw (deg).
    mocap_rate_hz, mocap_noise_mm, mocap_noise_deg : float
        Mocap rate (Hz) and white noise std (mm per axis, deg).
    encoder_rate_hz : float
    slip_sigma : float
        White relative slip std per 1 kHz integration step (the estimator assumes it too).
    wheel_walk : float
        Additive wheel-angle random walk, rad/sqrt(s) (the estimator assumes it too).
    encoder_jitter_ms : float
        Timing jitter of each wheel's reading against its stamp, ms (the estimator assumes it
        too, :attr:`calib.estimate.noise.NoiseModel.stamp_jitter_s`).
    slip_burst_rate_hz, burst_slip_sigma : float
        Slip bursts (not in the estimator's noise model).
    models : tuple of str
        The models calibrated per robot.
    estimator : str
        Calibration back end.
    estimate_marker : bool
    estimate_noise : bool
        Estimate the noise levels from each robot's residuals (variance components, as
        ``calibrate`` does without noise flags) instead of giving the scenario's own; the
        estimated levels are recorded per robot (``<model>_noise_<level>``).
        Also estimate the marker offset (its errors then join the parameter errors).
    sweep_parameter : str or None
        One of :data:`SWEEP_PARAMETERS`, with ``sweep_values``.
    sweep_values : tuple of float
    """

    name: str = "custom"
    description: str = ""
    duration_s: float = 60.0
    trajectory: str = "exciting"
    held_out_s: float = 20.0
    held_out_trajectory: str = "exciting"
    truth_model: ModelName = "shared"
    skew_max_deg: float = 3.0
    radius_frac: float = 0.02
    arm_frac: float = 0.02
    marker_offset_mm: float = 0.0
    marker_yaw_deg: float = 0.0
    mocap_rate_hz: float = 100.0
    mocap_noise_mm: float = 0.5
    mocap_noise_deg: float = 0.1
    encoder_rate_hz: float = 100.0
    slip_sigma: float = 0.01
    slip_burst_rate_hz: float = 0.0
    burst_slip_sigma: float = 0.3
    wheel_walk: float = 0.0
    encoder_jitter_ms: float = 0.0
    models: tuple[ModelName, ...] = ("shared", "per-wheel")
    estimator: EstimatorName = "graph"
    estimate_marker: bool = False
    estimate_noise: bool = False
    sweep_parameter: str | None = None
    sweep_values: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        for key in _NUMBER_FIELDS:
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise InputError(f"scenario {self.name!r}: {key} must be a finite number, "
                                 f"got {v!r}")
            if v < 0 or (key in _POSITIVE_FIELDS and v == 0):
                raise InputError(f"scenario {self.name!r}: {key} must be "
                                 f"{'> 0' if key in _POSITIVE_FIELDS else '>= 0'}, got {v!r}")
            if key in MAX_FIELDS and v > MAX_FIELDS[key]:
                raise InputError(f"scenario {self.name!r}: {key} must be at most "
                                 f"{MAX_FIELDS[key]:g}, got {v!r}")
        for key in ("trajectory", "held_out_trajectory"):
            if getattr(self, key) not in TRAJECTORY_NAMES:
                raise InputError(f"scenario {self.name!r}: {key} must be one of "
                                 f"{', '.join(TRAJECTORY_NAMES)}, got {getattr(self, key)!r}")
        if self.truth_model not in MODEL_NAMES:
            raise InputError(f"scenario {self.name!r}: truth_model must be one of "
                             f"{', '.join(MODEL_NAMES)}, got {self.truth_model!r}")
        if not self.models or any(m not in MODEL_NAMES for m in self.models) \
                or len(set(self.models)) != len(self.models):
            raise InputError(f"scenario {self.name!r}: models must be distinct names of "
                             f"{', '.join(MODEL_NAMES)}, got {list(self.models)!r}")
        if self.truth_model == "per-wheel" and "shared" in self.models:
            raise InputError(f"scenario {self.name!r}: a per-wheel truth cannot be estimated "
                             "without bias by the shared model; use models: [per-wheel]")
        if self.estimator not in ESTIMATOR_NAMES:
            raise InputError(f"scenario {self.name!r}: estimator must be one of "
                             f"{', '.join(ESTIMATOR_NAMES)}, got {self.estimator!r}")
        if self.sweep_parameter is not None:
            if self.sweep_parameter not in SWEEP_PARAMETERS:
                raise InputError(f"scenario {self.name!r}: sweep parameter must be one of "
                                 f"{', '.join(SWEEP_PARAMETERS)}, got {self.sweep_parameter!r}")
            if not self.sweep_values:
                raise InputError(f"scenario {self.name!r}: a sweep needs values")
            for v in self.sweep_values:
                self.at(float(v))
        elif self.sweep_values:
            raise InputError(f"scenario {self.name!r}: sweep values without a sweep parameter")
        # what draw_truth refuses, refused here before any robot is drawn
        if self.skew_max_deg >= 45 or self.radius_frac >= 0.5 or self.arm_frac >= 0.5:
            raise InputError(f"scenario {self.name!r}: skew_max_deg must be below 45 and "
                             "radius_frac, arm_frac below 0.5")

    @property
    def points(self) -> list[tuple[float | None, Scenario]]:
        """``(swept value, scenario at that value)``; one ``(None, self)`` without a sweep."""
        if self.sweep_parameter is None:
            return [(None, self)]
        return [(float(v), self.at(float(v))) for v in self.sweep_values]

    def with_sweep(self, parameter: str, values: Sequence[float]) -> Scenario:
        """This scenario with its sweep replaced (checked as a scenario file's sweep is)."""
        return replace(self, sweep_parameter=parameter, sweep_values=tuple(map(float, values)))

    def at(self, value: float) -> Scenario:
        """This scenario without its sweep, its swept field set to ``value``."""
        if self.sweep_parameter is None:
            raise InputError(f"scenario {self.name!r} has no sweep")
        changes: dict[str, Any] = {"sweep_parameter": None, "sweep_values": (),
                                   SWEEP_PARAMETERS[self.sweep_parameter]: value}
        return replace(self, **changes)

    def noise_model(self) -> NoiseModel:
        """The noise model the estimators assume: the scenario's own white noise."""
        return NoiseModel(self.mocap_noise_mm * 1e-3, self.mocap_noise_deg, self.slip_sigma,
                          wheel_walk=self.wheel_walk,
                          stamp_jitter_s=self.encoder_jitter_ms * 1e-3)

    def as_dict(self) -> dict[str, Any]:
        """Plain mapping (the fields a scenario file holds)."""
        d = asdict(self)
        d["models"] = list(self.models)
        d["sweep_values"] = list(self.sweep_values)
        return d


_SCENARIO_FIELDS = tuple(f.name for f in fields(Scenario))
_NUMBER_FIELDS = ("duration_s", "held_out_s", "skew_max_deg", "radius_frac", "arm_frac",
                  "marker_offset_mm", "marker_yaw_deg", "mocap_rate_hz", "mocap_noise_mm",
                  "mocap_noise_deg", "encoder_rate_hz", "slip_sigma", "slip_burst_rate_hz",
                  "burst_slip_sigma", "wheel_walk", "encoder_jitter_ms")
_POSITIVE_FIELDS = ("duration_s", "held_out_s", "mocap_rate_hz", "mocap_noise_mm",
                    "mocap_noise_deg", "encoder_rate_hz")
#: Largest value of a size field of a scenario (rates in Hz, lengths in s): beyond them a robot
#: is not a calibration run any more, and its memory would be that of a whole machine. Within
#: them :func:`robot_memory` still checks the memory a batch needs before it starts.
MAX_FIELDS = {"mocap_rate_hz": 10_000.0, "encoder_rate_hz": 10_000.0,
              "slip_burst_rate_hz": 1_000.0, "duration_s": 86_400.0, "held_out_s": 86_400.0}
#: Most robots per sweep point, and tasks (robots of every point) in one batch.
MAX_ROBOTS = 100_000
MAX_TASKS = 1_000_000


def scenario_names() -> tuple[str, ...]:
    """Names of the bundled scenario files (``sim/scenarios/NAME.yaml``), sorted."""
    return tuple(sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")))


def scenario_from_mapping(data: Any, source: str = "scenario") -> Scenario:
    """A :class:`Scenario` from a parsed scenario document.

    The document is a mapping of :class:`Scenario` fields, plus an optional
    ``sweep: {parameter: NAME, values: [...]}``.

    Raises
    ------
    InputError
        For a document that is not a mapping, an unknown field (named with the closest one), a
        value of the wrong type or out of range.
    """
    if not isinstance(data, Mapping):
        raise InputError(f"{source}: a scenario file is a mapping of fields, got "
                         f"{type(data).__name__}")
    allowed = [f for f in _SCENARIO_FIELDS if f not in ("sweep_parameter", "sweep_values")]
    allowed.append("sweep")
    kwargs: dict[str, Any] = {}
    for key, value in data.items():
        if not isinstance(key, str) or key not in allowed:
            close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}?" if close else f"expected {', '.join(allowed)}"
            raise InputError(f"{source}: unknown field {key!r}; {hint}")
        if key == "sweep":
            param, values = _parse_sweep(value, source)
            kwargs["sweep_parameter"], kwargs["sweep_values"] = param, values
        elif key == "models":
            if isinstance(value, str) or not isinstance(value, Sequence):
                raise InputError(f"{source}: models must be a list of model names")
            kwargs[key] = tuple(value)
        elif key in ("name", "description", "trajectory", "held_out_trajectory",
                     "truth_model", "estimator"):
            if not isinstance(value, str):
                raise InputError(f"{source}: {key} must be a string, got {value!r}")
            kwargs[key] = value
        elif key in ("estimate_marker", "estimate_noise"):
            if not isinstance(value, bool):
                raise InputError(f"{source}: {key} must be true or false")
            kwargs[key] = value
        else:
            kwargs[key] = value
    try:
        return Scenario(**kwargs)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None


def _parse_sweep(value: Any, source: str) -> tuple[str, tuple[float, ...]]:
    if not isinstance(value, Mapping) or set(value) != {"parameter", "values"}:
        raise InputError(f"{source}: sweep must be a mapping with 'parameter' and 'values'")
    values = value["values"]
    if isinstance(values, str) or not isinstance(values, Sequence) or not values or any(
            isinstance(v, bool) or not isinstance(v, (int, float)) for v in values):
        raise InputError(f"{source}: sweep values must be a non-empty list of numbers")
    return str(value["parameter"]), tuple(float(v) for v in values)


def load_scenario(spec: PathLike) -> Scenario:
    """A scenario by bundled name (:func:`scenario_names`) or from a YAML file.

    Raises
    ------
    InputError
        For an unknown name, an unreadable file or an invalid scenario (the message says which
        field and why).
    """
    text = str(spec)
    path = Path(spec)
    if text in scenario_names() and not path.exists():
        path = SCENARIO_DIR / f"{text}.yaml"
    elif not path.exists():
        raise InputError(f"{text}: no such scenario file or name; bundled scenarios: "
                         f"{', '.join(scenario_names())}")
    try:
        data = load_yaml(path, "scenario file")
    except RobotFileError as exc:
        raise InputError(str(exc)) from None
    return scenario_from_mapping(data, str(path))


def parse_sweep_option(text: str) -> tuple[str, tuple[float, ...]]:
    """``--sweep NAME=V1,V2,...`` as ``(NAME, values)``.

    Raises
    ------
    InputError
        If it is not ``NAME=numbers`` or the name is not in :data:`SWEEP_PARAMETERS`.
    """
    name, sep, rest = text.partition("=")
    name = name.strip()
    if not sep or name not in SWEEP_PARAMETERS:
        raise InputError(f"--sweep: expected NAME=V1,V2,... with NAME one of "
                         f"{', '.join(SWEEP_PARAMETERS)}, got {text!r}")
    try:
        values = tuple(float(v) for v in rest.split(",") if v.strip())
    except ValueError:
        raise InputError(f"--sweep: values must be numbers, got {rest!r}") from None
    if not values or not all(math.isfinite(v) for v in values):
        raise InputError(f"--sweep: needs at least one finite value, got {rest!r}")
    return name, values
