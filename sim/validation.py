"""Synthetic validation: the standard scenario, an error study over seeds, and the Monte Carlo
batches of ``omnical validate``.

The standard scenario (issue 4): OMR IV, true skews within +-3 deg, one radius and one arm
within +-2 % (the shared model), an exciting run, 100 Hz encoders at 28 000 ticks/rev, 100 Hz
mocap with 0.5 mm / 0.1 deg noise, 1 % white wheel slip per 1 kHz step. The benchmarks, the
notebooks and the tests use these functions so they all mean the same scenario.

Monte Carlo batches (issue 9)
-----------------------------
A :class:`Scenario` (bundled by name from ``sim/scenarios/*.yaml`` or read from a YAML file by
:func:`load_scenario`) says how random robots are drawn (skews, radii, arms, marker offset),
simulated (run length, mocap noise, slip) and calibrated (models, back end), and optionally a
sweep of one of :data:`SWEEP_PARAMETERS`. :func:`run_validation` runs ``N`` robots per sweep
point: each is simulated, calibrated with every model, bounded (:func:`cramer_rao_bound`),
dead-reckoned and filtered (EKF) on a held-out run with the nominal, calibrated and true robots
(:func:`run_robot`). Robot ``i`` draws from child ``i`` of ``SeedSequence(seed)``, so the rows
do not depend on the number of workers or on the scheduler: in process, a process pool, or a
Dask cluster (:func:`execute`). Each row is written atomically to ``RESULTS_DIR/robots/`` as
soon as it is done; ``resume`` computes only the missing ones. The rows are gathered into
``results.parquet`` (``results.csv`` without pyarrow), summarised in ``summary.json``
(:func:`summarise_batch`: RMSE against the bound, coverage of the 95 % intervals, odometry
improvement), plotted, and shown by ``index.html``.
"""

from __future__ import annotations

import contextlib
import csv
import difflib
import hashlib
import json
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, fields, replace
from functools import partial
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from scipy.optimize import least_squares

import calib
from calib import kinematics
from calib._files import atomic_write, is_within, same_file
from calib._json import to_json_types
from calib._typing import (
    ESTIMATOR_NAMES,
    MODEL_NAMES,
    Array,
    EstimatorName,
    ModelName,
    PathLike,
)
from calib.budget import check_count, check_memory
from calib.demo import evaluate_robots, filter_track_at_truth
from calib.errors import InputError, OmnicalError, RobotFileError
from calib.estimate import EstimationOptions, NoiseModel, calibrate, cramer_rao_bound
from calib.evaluate import track_errors
from calib.html import Figure, Files, Page, Section, Table, Text, write_index
from calib.odometry.batch import run_batch
from calib.odometry.ekf import OdometryConfig
from calib.report import pyplot, save_png
from calib.robot import Calibration, Robot, load_yaml
from calib.runlog import RunLog
from sim.kinematic import SlipSettings
from sim.sensors import EncoderSettings, MocapSettings, SensorSettings, SimResult, simulate_run
from sim.trajectories import TRAJECTORY_NAMES, exciting, make_trajectory
from sim.truth import draw_truth

try:  # the columnar results file; CSV without it
    import pyarrow as pa
    import pyarrow.parquet as pq
except ImportError:  # pragma: no cover - pyarrow is installed with the dist extra
    pa = pq = None  # type: ignore[assignment]
try:  # --scheduler (the dist extra)
    import distributed
except ImportError:  # pragma: no cover
    distributed = None  # type: ignore[assignment]

#: From internal units (rad, m) to report units (deg, um, um) of the shared model.
REPORT_UNITS = np.array([np.degrees(1.0)] * 3 + [1e6, 1e6])
REPORT_NAMES = ("skew_1 deg", "skew_2 deg", "skew_3 deg", "r um", "L um")


def shared_truth(nominal: Robot, rng: np.random.Generator, skew_max_deg: float = 3.0,
                 frac: float = 0.02) -> Robot:
    """A true robot of the shared model: skews within +-skew_max_deg, one r and one L +-frac."""
    t = draw_truth(nominal, rng, skew_max_deg, frac, frac).robot.params("per-wheel")
    n = nominal.n_wheels
    return nominal.with_params("shared", np.r_[t[:n], t[n], t[2 * n]])


def standard_scenario(seed: int, duration_s: float = 120.0, slip_sigma: float = 0.01,
                      nominal: Robot | None = None) -> tuple[Robot, Robot, SimResult]:
    """``(nominal, truth, simulation)`` of the standard scenario for one seed."""
    nominal = nominal or Robot.nominal_omr4()
    rng = np.random.default_rng(seed)
    truth = shared_truth(nominal, rng)
    res = simulate_run(nominal, truth, exciting(rng, duration_s=duration_s), duration_s, rng,
                       SensorSettings(), SlipSettings(slip_sigma=slip_sigma))
    return nominal, truth, res


@dataclass(frozen=True)
class SeedOutcome:
    """One seed of an error study (internal units: rad, m)."""

    seed: int
    error: Array  # estimate - truth, shape (5,)
    reported_std: Array
    crb_std: Array
    seconds: float


def run_seed(seed: int, duration_s: float = 120.0,
             estimator: EstimatorName = "graph") -> SeedOutcome:
    """Simulate, calibrate and bound one seed of the standard scenario."""
    nominal, truth, res = standard_scenario(seed, duration_s)
    crb, _ = cramer_rao_bound([res.log], truth, EstimationOptions(), [res.truth_pose])
    t0 = time.perf_counter()
    result = calibrate([res.log], nominal, EstimationOptions(), estimator)
    dt = time.perf_counter() - t0
    sol = result.solution
    return SeedOutcome(seed, sol.p - truth.params("shared"), np.sqrt(np.diag(sol.covariance)),
                       np.sqrt(np.diag(crb)), dt)


def error_study(seeds: Iterable[int], duration_s: float = 120.0,
                estimator: EstimatorName = "graph",
                mapper: Callable[..., Iterable[Any]] = map) -> list[SeedOutcome]:
    """:func:`run_seed` over seeds; ``mapper`` may be an executor's ``map`` (or dask's)."""
    return list(mapper(partial(run_seed, duration_s=duration_s, estimator=estimator),
                       list(seeds)))


def summarise(outcomes: list[SeedOutcome]) -> dict[str, Array]:
    """The figures of an error study, in report units (deg, um, um).

    Returns
    -------
    dict
        ``rmse``, ``crb`` (mean CRB std), ``rmse_over_crb`` and ``reported_over_empirical``
        (mean reported std over the spread of the errors), each shape (5,);
        ``normalised_errors`` (error / reported std, shape (seeds, 5)); and
        ``mean_squared_normalised_error``, shape (): about 1 when the reported std is honest,
        4 when it is half what it should be.
    """
    err = np.array([o.error for o in outcomes]) * REPORT_UNITS
    rep = np.array([o.reported_std for o in outcomes]) * REPORT_UNITS
    crb = np.array([o.crb_std for o in outcomes]) * REPORT_UNITS
    rmse = np.sqrt(np.mean(err**2, axis=0))
    spread = np.std(err, axis=0, ddof=1) if len(outcomes) > 1 else np.full(5, np.nan)
    z = err / rep
    return {"rmse": rmse, "crb": crb.mean(axis=0), "rmse_over_crb": rmse / crb.mean(axis=0),
            "reported_over_empirical": rep.mean(axis=0) / spread,
            "normalised_errors": z, "mean_squared_normalised_error": np.asarray(np.mean(z**2))}


def naive_fit(log: RunLog, nominal: Robot) -> Array:
    """The one-off-script baseline: fit the shared model to the whole dead-reckoned path.

    Each run is dead-reckoned from its first mocap pose and the parameters are fitted to the
    position error at every mocap stamp. Under wheel slip its residuals are a random walk, so
    longer runs do not help it (``benchmarks/bench_slip.py``).

    Parameters
    ----------
    log : RunLog
    nominal : Robot
        The start and the fixed geometry (drive directions, signs, resolution).

    Returns
    -------
    ndarray, shape (5,)
        Shared-model parameters (rad, m).
    """
    inc = np.diff(log.ticks_at(log.gt_t), axis=0)

    def resid(p: Array) -> Array:
        rob = nominal.with_params("shared", p)
        est = kinematics.dead_reckon(rob.wheel_matrix(), inc, rob.ticks_per_rev,
                                     rob.encoder_sign, log.gt_pose[0])
        return (est[:, :2] - log.gt_pose[:, :2]).ravel()

    p0 = nominal.params("shared")
    scale = np.concatenate([np.ones(nominal.n_wheels), [nominal.radius[0], nominal.arm[0]]])
    return np.asarray(least_squares(resid, p0, x_scale=scale).x, dtype=np.float64)


# ============================================================================ Monte Carlo
# ``omnical validate``: a batch of random robots drawn from a named scenario, each simulated,
# calibrated with both models, bounded, dead-reckoned and filtered on a held-out run.

#: Where the named scenario files live (package data).
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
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


# ---------------------------------------------------------------------------- one robot
def robot_seed(seed: int, index: int) -> np.random.SeedSequence:
    """Robot ``index``'s seed: child ``index`` of ``SeedSequence(seed)``.

    The same as ``SeedSequence(seed).spawn(n)[index]`` for any ``n > index``, so a robot's
    draws depend on neither the batch size nor the order or place it is computed in.
    """
    return np.random.SeedSequence(seed, spawn_key=(index,))


def draw_robot(scenario: Scenario, nominal: Robot, rng: np.random.Generator) -> Calibration:
    """A true robot of the scenario (:func:`sim.truth.draw_truth`; a shared truth keeps wheel
    1's radius and arm for all wheels) with its marker offset."""
    cal = draw_truth(nominal, rng, scenario.skew_max_deg, scenario.radius_frac,
                     scenario.arm_frac, scenario.marker_offset_mm * 1e-3, scenario.marker_yaw_deg)
    if scenario.truth_model == "shared":
        p = cal.robot.params("per-wheel")
        n = nominal.n_wheels
        robot = cal.robot.with_params("shared", np.r_[p[:n], p[n], p[2 * n]])
        cal = replace(cal, robot=robot)
    return cal


def _sensors(scenario: Scenario) -> tuple[SensorSettings, SlipSettings]:
    sensors = SensorSettings(
        encoder=EncoderSettings(rate_hz=scenario.encoder_rate_hz,
                                jitter_s=scenario.encoder_jitter_ms * 1e-3),
        mocap=MocapSettings(rate_hz=scenario.mocap_rate_hz,
                            sigma_pos_m=scenario.mocap_noise_mm * 1e-3,
                            sigma_yaw_deg=scenario.mocap_noise_deg))
    slip = SlipSettings(slip_sigma=scenario.slip_sigma,
                        burst_rate_hz=scenario.slip_burst_rate_hz,
                        burst_slip_sigma=scenario.burst_slip_sigma,
                        wheel_walk=scenario.wheel_walk)
    return sensors, slip


def _one_line(exc: BaseException, limit: int = 200) -> str:
    """An exception as one short line (gtsam's messages span many)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _model_key(model: str) -> str:
    return model.replace("-", "_")


def parameter_names(scenario: Scenario, model: ModelName, n_wheels: int = 3) -> tuple[str, ...]:
    """Names of the parameters compared with the truth for ``model`` (model, then marker)."""
    names = kinematics.ParamModel.named(model, n_wheels).names
    return tuple(names) + (("marker_x", "marker_y") if scenario.estimate_marker else ())


def run_robot(scenario: Scenario, seed: int, index: int,
              nominal: Robot | None = None) -> dict[str, Any]:
    """Simulate, calibrate, bound and evaluate one robot of a scenario: one result row.

    The robot's four random streams (truth, trajectory, calibration run, held-out run) are the
    children of :func:`robot_seed`; the row is the same wherever and whenever it is computed,
    except its ``seconds_*`` timings.

    Parameters
    ----------
    scenario : Scenario
        Without a sweep (one of :attr:`Scenario.points`).
    seed : int
        The batch seed.
    index : int
        The robot's number in the batch.
    nominal : Robot, optional
        Default OMR IV.

    Returns
    -------
    dict
        Flat row: ``robot``, ``seed``; the truth ``true_<param>``; per model ``<m>`` (``shared``,
        ``per_wheel``): ``<m>_status`` (``ok``, ``unreliable`` or ``failed``), ``<m>_reason``,
        and per parameter ``<m>_err_<p>`` (estimate - truth), ``<m>_std_<p>`` (reported std)
        and ``<m>_crb_<p>`` (Cramer-Rao std) in rad and m; held-out odometry
        ``dr_final_<robot>_m``, ``dr_ape_<robot>_m`` (dead reckoning) and ``ekf_final_<robot>_m``
        (EKF) for the robots of :data:`ODOMETRY_ROBOTS` (NaN for a model that failed); and
        ``seconds_<step>`` for simulate, crb/calibrate per model, evaluate, ekf and total.
    """
    t_start = time.perf_counter()
    nominal = nominal or Robot.nominal_omr4()
    truth_rng, traj_rng, sim_rng, held_rng = (np.random.default_rng(s) for s in
                                              robot_seed(seed, index).spawn(4))
    row: dict[str, Any] = {"robot": index, "seed": seed}
    seconds: dict[str, float] = {}
    truth = draw_robot(scenario, nominal, truth_rng)
    true_pw = truth.robot.params("per-wheel")
    for name, v in zip(kinematics.ParamModel.per_wheel(nominal.n_wheels).names, true_pw,
                       strict=True):
        row[f"true_{name}"] = float(v)
    row["true_marker_x"] = truth.mocap_extrinsic.x_m
    row["true_marker_y"] = truth.mocap_extrinsic.y_m

    t = time.perf_counter()
    sensors, slip = _sensors(scenario)
    cal_run = simulate_run(nominal, truth, make_trajectory(scenario.trajectory,
                                                           scenario.duration_s, traj_rng),
                           scenario.duration_s, sim_rng, sensors, slip, name=f"robot{index}")
    held = simulate_run(nominal, truth, make_trajectory(scenario.held_out_trajectory,
                                                        scenario.held_out_s, held_rng),
                        scenario.held_out_s, held_rng, sensors, slip,
                        name=f"robot{index}-held-out")
    seconds["simulate"] = time.perf_counter() - t

    calibrated: dict[str, Calibration | None] = {}
    for model in scenario.models:
        key = _model_key(model)
        names = parameter_names(scenario, model, nominal.n_wheels)
        true_vec = np.r_[truth.robot.params(model),
                         [truth.mocap_extrinsic.x_m, truth.mocap_extrinsic.y_m]
                         if scenario.estimate_marker else []]
        # the scenario's own noise levels, given (as a noise flag gives them), unless the
        # scenario asks for them to be estimated from the residuals as calibrate does
        opts = EstimationOptions(model=model, marker_offset=scenario.estimate_marker,
                                 noise=scenario.noise_model(),
                                 estimate_noise=scenario.estimate_noise)
        status, reason = "ok", ""
        err = std = crb = np.full(len(names), np.nan)
        calibrated[key] = None
        t = time.perf_counter()
        try:
            result = calibrate([cal_run.log], nominal, opts, scenario.estimator)
            sol = result.solution
            err = sol.p[: len(names)] - true_vec
            std = np.sqrt(np.diag(sol.covariance))[: len(names)]
            calibrated[key] = result.calibration
            noise = result.calibration.noise
            if scenario.estimate_noise and noise is not None and noise.estimated:
                row[f"{key}_noise_jitter_ms"] = float(noise.stamp_jitter_ms or 0.0)
                row[f"{key}_noise_slip"] = float(noise.slip or 0.0)
                row[f"{key}_noise_wheel_walk"] = float(noise.wheel_walk or 0.0)
                row[f"{key}_noise_mocap_mm"] = float(noise.mocap_sigma_mm or 0.0)
                row[f"{key}_noise_mocap_deg"] = float(noise.mocap_sigma_deg or 0.0)
            if not result.reliable:
                status, reason = "unreliable", "; ".join(result.messages)
        except OmnicalError as exc:
            status, reason = "failed", f"{type(exc).__name__}: {_one_line(exc)}"
        seconds[f"calibrate_{key}"] = time.perf_counter() - t
        t = time.perf_counter()
        try:
            bound, _ = cramer_rao_bound([cal_run.log], truth.robot, opts, [cal_run.truth_pose])
            crb = np.sqrt(np.diag(bound))[: len(names)]
        except (OmnicalError, RuntimeError, np.linalg.LinAlgError) as exc:
            # gtsam reports an indeterminate system as a bare RuntimeError
            if status == "ok":
                status = "failed"
            reason = "; ".join(x for x in (reason, f"bound: {_one_line(exc)}") if x)
        seconds[f"crb_{key}"] = time.perf_counter() - t
        row[f"{key}_status"], row[f"{key}_reason"] = status, reason
        for i, name in enumerate(names):
            row[f"{key}_err_{name}"] = float(err[i])
            row[f"{key}_std_{name}"] = float(std[i])
            row[f"{key}_crb_{name}"] = float(crb[i])

    # held-out odometry, against the noise-free true base pose
    truth_log = replace(held.log, gt_pose=held.truth_pose)
    robots = {"nominal": nominal}
    for key in ("shared", "per_wheel"):
        cal = calibrated.get(key)
        if cal is not None:
            robots[key] = cal.robot
    robots["true"] = truth.robot
    t = time.perf_counter()
    dr = evaluate_robots([truth_log], robots)
    seconds["evaluate"] = time.perf_counter() - t
    t = time.perf_counter()
    ekf = ekf_final_errors(truth_log, robots)
    seconds["ekf"] = time.perf_counter() - t
    for key in ODOMETRY_ROBOTS:
        errs = dr.get(key)
        row[f"dr_final_{key}_m"] = errs[0].final_position_m if errs else math.nan
        row[f"dr_ape_{key}_m"] = errs[0].ape_rmse_m if errs else math.nan
        row[f"ekf_final_{key}_m"] = ekf.get(key, math.nan)
    seconds["total"] = time.perf_counter() - t_start
    for step, s in seconds.items():
        row[f"seconds_{step}"] = float(s)
    return row


def ekf_final_errors(log: RunLog, robots: Mapping[str, Robot]) -> dict[str, float]:
    """Final position error (m) of the odometry EKF (encoders only) per robot on one run.

    All robots are filtered together by the batched path (:func:`calib.odometry.batch.run_batch`,
    each robot taken as exact), each started at the ground-truth pose of the first encoder
    stamp; the error is taken at the last ground-truth stamp the track spans.

    Parameters
    ----------
    log : RunLog
        With ground truth.
    robots : mapping of str to Robot

    Returns
    -------
    dict of str to float
    """
    labels = list(robots)
    configs = [OdometryConfig.for_robot(robots[k]) for k in labels]
    heading = np.unwrap(log.gt_pose[:, 2])
    t0 = log.enc_t[0]
    start = np.array([np.interp(t0, log.gt_t, log.gt_pose[:, 0]),
                      np.interp(t0, log.gt_t, log.gt_pose[:, 1]),
                      np.interp(t0, log.gt_t, heading)])
    runs = run_batch([log] * len(labels), configs, np.tile(start, (len(labels), 1)))
    out = {}
    for label, run in zip(labels, runs, strict=True):
        t, est, truth = filter_track_at_truth(log, run)
        out[label] = track_errors(log.name, t, est, truth).final_position_m
    return out


# ---------------------------------------------------------------------------- the batch
@dataclass(frozen=True)
class Task:
    """One robot of one sweep point of a batch."""

    point: int
    sweep_value: float | None
    scenario: Scenario
    robot: int

    @property
    def file_name(self) -> str:
        """The robot's row file under ``RESULTS_DIR/robots/`` (:func:`row_file_name`)."""
        return row_file_name(self.point, self.robot)


def row_file_name(point: int, robot: int) -> str:
    """The row file of robot ``robot`` of sweep point ``point``: ``pPPP-rRRRRRR.json``."""
    return f"p{point:03d}-r{robot:06d}.json"


#: Files of a results folder.
ROBOTS_DIR = "robots"
BATCH_FILE = "batch.json"
SUMMARY_FILE = "summary.json"
RESULTS_PARQUET = "results.parquet"
RESULTS_CSV = "results.csv"


def batch_tasks(scenario: Scenario, n_robots: int) -> list[Task]:
    """Every robot of every sweep point, point-major.

    Raises
    ------
    InputError
        For more than :data:`MAX_ROBOTS` robots a point or :data:`MAX_TASKS` in all (checked
        before any task is built).
    """
    check_batch_size(scenario, n_robots)
    return [Task(k, value, point, i) for k, (value, point) in enumerate(scenario.points)
            for i in range(n_robots)]


def check_batch_size(scenario: Scenario, n_robots: int) -> None:
    """Refuse a batch of more than :data:`MAX_ROBOTS` robots a point or :data:`MAX_TASKS` tasks.

    Raises
    ------
    InputError
    """
    check_count(n_robots, MAX_ROBOTS, "robots (per sweep point)")
    check_count(n_robots * len(scenario.points), MAX_TASKS,
                f"robots times sweep points ({len(scenario.points)})")


#: Memory of one robot of a batch, measured (peak resident size of ``validate --workers 1``,
#: 30-150 s runs at 100-400 Hz, then rounded up by about half): per ground-truth sample and per
#: encoder sample of the calibration and held-out runs, per second of simulated motion (the
#: 1 kHz integration), and the interpreter with numpy, scipy and gtsam loaded.
BYTES_PER_MOCAP_SAMPLE = 4096
BYTES_PER_ENCODER_SAMPLE = 1024
BYTES_PER_SIMULATED_S = 16 * 1024
BYTES_PER_PROCESS = 400 * 2**20


def robot_memory(scenario: Scenario) -> float:
    """Bytes one robot of ``scenario`` needs at the most (the largest over its sweep points),
    without the :data:`BYTES_PER_PROCESS` of the process that computes it."""
    need = 0.0
    for _, point in scenario.points:
        seconds = point.duration_s + point.held_out_s
        need = max(need, seconds * (point.mocap_rate_hz * BYTES_PER_MOCAP_SAMPLE
                                    + point.encoder_rate_hz * BYTES_PER_ENCODER_SAMPLE
                                    + BYTES_PER_SIMULATED_S))
    return need


def check_batch_memory(scenario: Scenario, n_tasks: int, workers: int) -> None:
    """Refuse a batch whose robots would not fit in this machine's memory, before it starts.

    Each of ``min(workers, n_tasks)`` local worker processes holds one robot at a time (and a
    process of its own beyond the first).

    Raises
    ------
    InputError
        Naming the need and the memory available (:func:`calib.budget.check_memory`).
    """
    procs = max(1, min(int(workers), int(n_tasks)))
    need = procs * robot_memory(scenario) + (procs - 1) * BYTES_PER_PROCESS
    check_memory(need, f"one robot of scenario {scenario.name!r} "
                       f"({procs} at a time)" if procs > 1 else
                 f"one robot of scenario {scenario.name!r}")


def run_task(task: Task, seed: int) -> dict[str, Any]:
    """One task's row: :func:`run_robot` plus ``point`` and ``sweep_value``; a robot whose
    simulation or evaluation fails (an :class:`OmnicalError`) is a row of its reason."""
    head: dict[str, Any] = {"point": task.point, "sweep_value": task.sweep_value}
    try:
        return {**head, **run_robot(task.scenario, seed, task.robot)}
    except OmnicalError as exc:
        out = {**head, "robot": task.robot, "seed": seed}
        for m in task.scenario.models:
            out[f"{_model_key(m)}_status"] = "failed"
            out[f"{_model_key(m)}_reason"] = f"{type(exc).__name__}: {_one_line(exc)}"
        return out


class BatchProgress:
    """A progress bar on ``stream`` (stderr) with robots done, time per robot and time left.

    On a terminal the bar is redrawn in place; otherwise a line is written every 5 % of the
    batch. ``quiet`` silences it.
    """

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None,
                 quiet: bool = False, width: int = 30) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.quiet, self.width = quiet, width
        self.failed = 0
        self.t0 = time.perf_counter()
        self._last_step = -1

    def line(self) -> str:
        """The bar as text: ``[####....] 12/200 robots, 1 failed, 3.4 s/robot, ~11 min left``."""
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * round(frac * self.width)
        text = f"validate: [{bar:<{self.width}}] {self.done}/{self.total} robots"
        if self.failed:
            text += f", {self.failed} failed"
        new = self.done - self.start_done
        if new > 0:
            per = (time.perf_counter() - self.t0) / new
            left = per * (self.total - self.done)
            text += f", {per:.2f} s/robot, about {_duration(left)} left"
        return text

    def advance(self, failed: bool = False) -> None:
        """One more robot done."""
        self.done += 1
        self.failed += int(failed)
        if self.quiet:
            return
        if self.stream.isatty():
            self.stream.write("\r" + self.line())
            if self.done == self.total:
                self.stream.write("\n")
        else:
            step = int(20 * self.done / max(self.total, 1))
            if step != self._last_step or self.done == self.total:
                self._last_step = step
                self.stream.write(self.line() + "\n")
        self.stream.flush()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


#: Seconds to wait for a Dask scheduler to answer before the batch is refused.
CONNECT_TIMEOUT_S = 5.0
#: Address schemes of a Dask scheduler omnical can reach (TLS needs a security configuration
#: that omnical does not take; ``inproc://`` lives in one process only).
SCHEDULER_SCHEMES = ("tcp",)


def parse_scheduler(text: str) -> tuple[str, int | str]:
    """``local:K`` as ``("local", K)``, an address ``tcp://HOST:PORT`` as ``("address", it)``.

    Raises
    ------
    InputError
        For anything else: another scheme (``tls://`` needs a security configuration,
        ``inproc://`` is one process's own, ``http://`` is the dashboard, not the scheduler), a
        missing host or a port that is not 1-65535.
    """
    if text.startswith("local:"):
        k = text.partition(":")[2]
        if not k.isdigit() or int(k) < 1:
            raise InputError(f"--scheduler: local:K needs a worker count K >= 1, got {text!r}")
        check_count(int(k), MAX_LOCAL_WORKERS, "--scheduler local:K workers")
        return "local", int(k)
    scheme, sep, rest = text.partition("://")
    if not sep or not rest:
        raise InputError(f"--scheduler: expected local:K or an address such as "
                         f"tcp://HOST:8786, got {text!r}")
    if scheme not in SCHEDULER_SCHEMES:
        why = {"tls": "TLS needs a security configuration that omnical does not take",
               "inproc": "an in-process address is not reachable from this program",
               "http": "that is the dashboard's address; the scheduler listens on tcp://",
               "https": "that is the dashboard's address; the scheduler listens on tcp://"}
        raise InputError(f"--scheduler {text}: {why.get(scheme, f'unknown scheme {scheme!r}')}"
                         f"; give tcp://HOST:PORT or local:K")
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise InputError(f"--scheduler {text}: expected tcp://HOST:PORT with a port "
                         "1-65535")
    return "address", text


def probe_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Open (and close) a TCP connection to a ``tcp://HOST:PORT`` scheduler address: a refused
    or unreachable address fails at once instead of after Dask's retries.

    Raises
    ------
    InputError
        Naming the address and why it cannot be reached.
    """
    kind, value = parse_scheduler(address)
    if kind != "address":
        return
    host, _, port = str(value).partition("://")[2].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        why = (f"no answer within {timeout_s:g} s" if isinstance(exc, TimeoutError)
               else exc.strerror or str(exc))
        raise InputError(f"--scheduler {address}: cannot connect to {host} port {port} "
                         f"({why}); is the scheduler running there?") from None


#: Most local worker processes (``--workers``, ``local:K``).
MAX_LOCAL_WORKERS = 256


def _worker_init() -> None:
    """Initializer of a local worker process: it dies with the program that started it.

    On Linux the kernel kills it when its parent dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``);
    everywhere a daemon thread polls the parent's process id and ends the worker once the
    parent is gone (``kill -9`` of the parent included). Ctrl-C at a terminal goes to the whole
    process group: the worker ignores it and leaves the interrupt to its parent, which ends
    its workers; SIGTERM ends the worker at once.
    """
    parent = os.getppid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="omnical-parent-watch", daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (an interrupt or error in the parent), without
    waiting for the robots they are computing."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(OSError, AttributeError, ValueError):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(OSError, AttributeError, ValueError, AssertionError):
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()


OnRow = Callable[[Task, dict[str, Any]], None]


def execute(tasks: Sequence[Task], seed: int, on_row: OnRow, workers: int = 1,
            scheduler: str | None = None) -> None:
    """Run ``tasks`` and hand each row to ``on_row`` (in this process) as soon as it is done.

    Parameters
    ----------
    tasks : sequence of Task
    seed : int
    on_row : callable
        ``on_row(task, row)``, called in completion order.
    workers : int
        Without ``scheduler``: 1 runs in this process, more a
        :class:`concurrent.futures.ProcessPoolExecutor` of that many processes.
    scheduler : str, optional
        ``local:K``: a Dask ``LocalCluster`` of K single-threaded worker processes on the
        loopback interface, dashboard off; an address (``tcp://HOST:8786``): the Dask cluster
        there (its workers need omnical installed).

    Raises
    ------
    InputError
        For a bad scheduler, a missing ``dask.distributed`` or a cluster that cannot be reached.
    """
    if scheduler is None:
        if workers <= 1:
            for task in tasks:
                on_row(task, run_task(task, seed))
            return
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
        try:
            futures = {pool.submit(run_task, task, seed): task for task in tasks}
            for fut in as_completed(futures):
                on_row(futures[fut], fut.result())
        except BaseException:
            _stop_workers(pool)
            raise
        pool.shutdown(wait=True)
        return
    kind, value = parse_scheduler(scheduler)
    if distributed is None:
        raise InputError("--scheduler needs dask.distributed: pip install 'omnical[dist]'")
    with contextlib.ExitStack() as stack:
        if kind == "local":
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=int(value), threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            probe_scheduler(str(value))
            try:
                client = stack.enter_context(distributed.Client(
                    str(value), timeout=CONNECT_TIMEOUT_S))
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise InputError(f"--scheduler {value}: cannot reach a Dask scheduler at that "
                                 f"address within {CONNECT_TIMEOUT_S:g} s "
                                 f"({_one_line(exc)})") from None
        submitted = {}
        for task in tasks:
            remote = client.submit(run_task, task, seed, pure=False)
            submitted[remote.key] = (remote, task)
        for remote in distributed.as_completed([f for f, _ in submitted.values()]):
            on_row(submitted[remote.key][1], remote.result())


def code_fingerprint() -> str:
    """A short hash of the source of the ``calib`` and ``sim`` packages (their ``.py`` files).

    A results folder records it: rows that another version of the estimators, the noise model
    or the simulator computed are not comparable with new ones, so ``--resume`` refuses to mix
    them.
    """
    digest = hashlib.sha256()
    for root in (Path(str(calib.__file__)).parent, Path(__file__).parent):
        for path in sorted(root.rglob("*.py")):
            digest.update(path.relative_to(root.parent).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _batch_record(scenario: Scenario, seed: int) -> dict[str, Any]:
    return {"scenario": scenario.as_dict(), "seed": seed, "code": code_fingerprint()}


def prepare_results_dir(results_dir: PathLike, scenario: Scenario, seed: int,
                        resume: bool) -> set[str]:
    """Create or check a results folder; the names of the robot files already in it.

    Raises
    ------
    InputError
        If the folder is not empty and ``resume`` is false; if ``resume`` is true and the folder
        was made by another scenario, seed or version of the code (:func:`code_fingerprint`);
        if it is a file.
    """
    out = Path(results_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: is a file; expected a results folder")
    record = _batch_record(scenario, seed)
    if out.is_dir() and not resume and _unstarted_batch(out):
        _remove_new_batch(out, created=False)  # a batch killed before its first robot
    if out.is_dir() and any(out.iterdir()):
        if not resume:
            raise InputError(f"{out}: results folder is not empty; pass --resume to continue "
                             "its batch, or choose a new folder")
        try:
            stored = json.loads((out / BATCH_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"{out}: not a validate results folder (no readable {BATCH_FILE}: "
                             f"{_one_line(exc)})") from None
        if not isinstance(stored, dict) or not isinstance(stored.get("scenario"), dict):
            raise InputError(f"{out / BATCH_FILE}: not the record of a validate batch (expected "
                             "a mapping with its scenario, seed and code); start a new results "
                             "folder")
        if stored.get("seed") != seed:
            raise InputError(f"{out}: --resume with seed {seed}, but the batch was started with "
                             f"seed {stored.get('seed')}")
        if stored.get("code") != record["code"]:
            was = stored.get("code") or "an older omnical that did not record it"
            raise InputError(f"{out}: --resume with another version of omnical (code "
                             f"{record['code']}, the batch's {was}): its rows and new ones would "
                             "not be comparable; start a new results folder")
        if stored.get("scenario") != to_json_types(record["scenario"]):
            diff = sorted(k for k, v in record["scenario"].items()
                          if stored.get("scenario", {}).get(k) != to_json_types(v))
            raise InputError(f"{out}: --resume with a different scenario than the stored one "
                             f"(differs in {', '.join(diff) or 'its fields'})")
        robots = out / ROBOTS_DIR
        return {p.name for p in robots.glob("p*-r*.json")} if robots.is_dir() else set()
    try:
        (out / ROBOTS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create results folder ({exc.strerror or exc})") from None
    with atomic_write(out / BATCH_FILE) as fh:
        json.dump(to_json_types(record), fh, indent=2)
    return set()


def write_row(results_dir: PathLike, task: Task, row: Mapping[str, Any]) -> Path:
    """Write one robot's row atomically as ``robots/<task file>`` (non-finite values as null)."""
    path = Path(results_dir) / ROBOTS_DIR / task.file_name
    with atomic_write(path) as fh:
        json.dump(to_json_types(dict(row), nonfinite="null"), fh, allow_nan=False)
    return path


def read_row(path: PathLike) -> dict[str, Any]:
    """One robot's row file, checked: a JSON mapping whose ``point`` and ``robot`` are those of
    its file name (:attr:`Task.file_name`).

    Raises
    ------
    InputError
        For a file that is unreadable, truncated, empty or of another shape, naming it (delete
        it to compute that robot again).
    """
    p = Path(path)
    try:
        row = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{p}: not a readable robot row ({_one_line(exc)}); delete it to "
                         "compute that robot again") from None
    ok = isinstance(row, dict) and all(
        isinstance(row.get(k), int) and not isinstance(row.get(k), bool) and row[k] >= 0
        for k in ("point", "robot"))
    if not ok or p.name != row_file_name(row["point"], row["robot"]):
        raise InputError(f"{p}: not the row of robot file {p.name} (expected a mapping with "
                         "its point and robot); delete it to compute that robot again")
    return row


def read_rows(results_dir: PathLike) -> list[dict[str, Any]]:
    """Every robot row of a results folder (:func:`read_row`), ordered by point then robot."""
    rows = [read_row(p) for p in (Path(results_dir) / ROBOTS_DIR).glob("p*-r*.json")]
    return sorted(rows, key=lambda r: (r["point"], r["robot"]))


def row_failed(row: Mapping[str, Any]) -> bool:
    """Whether any model of the row did not give a reliable estimate."""
    return any(v != "ok" for k, v in row.items() if k.endswith("_status"))


def columns_of(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Column names in first-seen order over the rows."""
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def write_table(results_dir: PathLike, rows: Sequence[Mapping[str, Any]]) -> Path:
    """The rows as one columnar file: ``results.parquet`` (pyarrow) or ``results.csv``.

    Missing and non-finite values are nulls (NaN in pandas); status and reason columns are
    strings, every other column a float64 or int64.
    """
    cols = columns_of(rows)
    data = {c: [r.get(c) for r in rows] for c in cols}
    if pa is not None and pq is not None:
        types = {c: pa.string() if c.endswith(("_status", "_reason")) else
                 pa.int64() if c in ("point", "robot", "seed") else pa.float64() for c in cols}
        table = pa.table({c: pa.array(v, type=types[c]) for c, v in data.items()})
        path = Path(results_dir) / RESULTS_PARQUET
        with atomic_write(path, "wb") as fh:
            pq.write_table(table, fh)
        return path
    path = Path(results_dir) / RESULTS_CSV
    with atomic_write(path) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    return path


def read_table(path: PathLike) -> dict[str, list[Any]]:
    """A results file (Parquet or CSV) as columns of Python values (None for missing)."""
    p = Path(path)
    if p.suffix == ".parquet":
        if pq is None:
            raise InputError(f"{p}: reading Parquet needs pyarrow")
        return dict(pq.read_table(p).to_pydict())
    with p.open(encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        out: dict[str, list[Any]] = {c: [] for c in reader.fieldnames or []}
        for r in reader:
            for c, v in r.items():
                out[c].append(None if v == "" else v)
        return out


def timing_column(name: str) -> bool:
    """Whether a column holds wall-clock timings (the only ones that differ between reruns)."""
    return name.startswith("seconds_")


# ---------------------------------------------------------------------------- summaries
def report_scale(param: str) -> tuple[float, str]:
    """Factor and unit of a parameter in reports: skews in deg, lengths in mm."""
    return (float(np.degrees(1.0)), "deg") if param.startswith("skew") else (1e3, "mm")


def _column(rows: Sequence[Mapping[str, Any]], key: str) -> Array:
    return np.array([math.nan if r.get(key) is None else float(r[key]) for r in rows])


def summarise_model(rows: Sequence[Mapping[str, Any]], scenario: Scenario,
                    model: ModelName) -> dict[str, Any]:
    """Figures of one model over the rows of one sweep point.

    Returns
    -------
    dict
        ``robots``, ``ok``, ``unreliable``, ``failed`` (counts), ``reasons`` (the first few
        failure reasons) and ``parameters``: per parameter ``unit``, ``rmse`` and ``crb`` (the
        root-mean-square Cramer-Rao std) in report units, ``rmse_over_crb``,
        ``mean_reported_std`` and ``coverage_95`` (fraction of robots whose true value is inside
        the reported 95 % interval), over the robots with a reliable estimate.
    """
    key = _model_key(model)
    status = [r.get(f"{key}_status") for r in rows]
    ok = [r for r, s in zip(rows, status, strict=True) if s == "ok"]
    params = {}
    for p in parameter_names(scenario, model):
        scale, unit = report_scale(p)
        err = _column(ok, f"{key}_err_{p}") * scale
        std = _column(ok, f"{key}_std_{p}") * scale
        crb = _column(ok, f"{key}_crb_{p}") * scale
        rmse = float(np.sqrt(np.mean(err**2))) if ok else math.nan
        crb_rms = float(np.sqrt(np.mean(crb**2))) if ok else math.nan
        params[p] = {"unit": unit, "rmse": rmse, "crb": crb_rms,
                     "rmse_over_crb": rmse / crb_rms if ok else math.nan,
                     "mean_reported_std": float(np.mean(std)) if ok else math.nan,
                     "coverage_95": float(np.mean(np.abs(err) <= Z95 * std)) if ok
                     else math.nan}
    reasons = [r.get(f"{key}_reason") for r, s in zip(rows, status, strict=True) if s != "ok"]
    return {"robots": len(rows), "ok": len(ok), "unreliable": status.count("unreliable"),
            "failed": status.count("failed"), "reasons": sorted({str(x) for x in reasons})[:5],
            "parameters": params}


def summarise_odometry(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Median held-out final position errors (m) of dead reckoning and the EKF per robot, and
    the improvement of each calibrated robot over the nominal one (median ratio)."""
    out: dict[str, Any] = {}
    for kind in ("dr_final", "ekf_final", "dr_ape"):
        med = {}
        for robot in ODOMETRY_ROBOTS:
            col = _column(rows, f"{kind}_{robot}_m")
            med[robot] = float(np.nanmedian(col)) if np.isfinite(col).any() else math.nan
        out[f"{kind}_median_m"] = med
        nominal = _column(rows, f"{kind}_nominal_m")
        gains = {}
        for robot in ("shared", "per_wheel", "true"):
            ratio = nominal / _column(rows, f"{kind}_{robot}_m")
            gains[robot] = float(np.nanmedian(ratio)) if np.isfinite(ratio).any() else math.nan
        out[f"{kind}_improvement"] = gains
    return out


def summarise_batch(rows: Sequence[Mapping[str, Any]], scenario: Scenario) -> dict[str, Any]:
    """The ``summary.json`` of a batch: per sweep point, per model and the odometry."""
    points = []
    for k, (value, point) in enumerate(scenario.points):
        sub = [r for r in rows if r["point"] == k]
        seconds = _column(sub, "seconds_total")
        points.append({
            "point": k, "sweep_value": value, "robots": len(sub),
            "models": {m: summarise_model(sub, point, m) for m in point.models},
            "odometry": summarise_odometry(sub),
            "seconds_per_robot": float(np.mean(seconds)) if sub else math.nan,
        })
    return {"scenario": scenario.name, "sweep_parameter": scenario.sweep_parameter,
            "robots": len(rows), "points": points}


# ---------------------------------------------------------------------------- plots, page
def _short(model: str) -> str:
    return "per-wheel" if model in ("per-wheel", "per_wheel") else model


def plot_bound(summary_point: Mapping[str, Any], path: PathLike) -> Path:
    """RMSE over the bound and coverage of the 95 % intervals per parameter, one column of
    panels per model."""
    plt = pyplot()
    models = list(summary_point["models"])
    fig, axes = plt.subplots(2, len(models), figsize=(4.5 * len(models), 6), squeeze=False)
    for j, m in enumerate(models):
        params = summary_point["models"][m]["parameters"]
        names = list(params)
        x = np.arange(len(names))
        ax1, ax2 = axes[0, j], axes[1, j]
        ax1.bar(x, [params[p]["rmse_over_crb"] for p in names], 0.6, color="C0")
        ax2.bar(x, [params[p]["coverage_95"] for p in names], 0.6, color="C1")
        ax1.axhline(1.0, color="k", lw=0.8)
        ax1.axhline(1.5, color="r", ls="--", lw=0.8, label="1.5x bound")
        ax2.axhspan(0.90, 0.98, color="g", alpha=0.15, label="90-98 %")
        ax2.axhline(0.95, color="k", lw=0.8)
        ax2.set_ylim(0.0, 1.05)
        ax1.set_title(f"{_short(m)} model")
        for ax in (ax1, ax2):
            ax.set_xticks(x, names, rotation=30, fontsize=8)
        if j == 0:
            ax1.set_ylabel("RMSE / Cramer-Rao bound")
            ax2.set_ylabel("coverage of 95 % intervals")
            ax1.legend(fontsize=8)
            ax2.legend(fontsize=8, loc="lower right")
    fig.tight_layout()
    return save_png(fig, path)


def plot_normalised(rows: Sequence[Mapping[str, Any]], scenario: Scenario,
                    path: PathLike) -> Path:
    """Histogram of error / reported std over every parameter, against N(0, 1), per model."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    grid = np.linspace(-4, 4, 200)
    for m in scenario.models:
        key = _model_key(m)
        ok = [r for r in rows if r.get(f"{key}_status") == "ok"]
        z = np.concatenate([_column(ok, f"{key}_err_{p}") / _column(ok, f"{key}_std_{p}")
                            for p in parameter_names(scenario, m)]) if ok else np.array([])
        z = z[np.isfinite(z)]
        if z.size:
            ax.hist(np.clip(z, -4, 4), bins=40, range=(-4, 4), density=True, alpha=0.5,
                    label=f"{_short(m)} ({z.size} values)")
    ax.plot(grid, np.exp(-grid**2 / 2) / np.sqrt(2 * np.pi), "k", label="N(0, 1)")
    ax.set_xlabel("(estimate - truth) / reported std")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_png(fig, path)


def plot_odometry(rows: Sequence[Mapping[str, Any]], path: PathLike) -> Path:
    """Held-out final position errors of dead reckoning and the EKF, per robot (box plots)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 4), sharey=True)
    for ax, kind, title in zip(axes, ("dr_final", "ekf_final"), ("dead reckoning", "EKF"),
                               strict=True):
        data, labels = [], []
        for robot in ODOMETRY_ROBOTS:
            col = _column(rows, f"{kind}_{robot}_m") * 1e3
            col = col[np.isfinite(col)]
            if col.size:
                data.append(col)
                labels.append(_short(robot))
        if data:
            ax.boxplot(data)
            ax.set_xticks(np.arange(1, len(data) + 1), labels)
        ax.set_title(f"held-out final position error, {title}")
        ax.set_yscale("log")
    axes[0].set_ylabel("mm")
    fig.tight_layout()
    return save_png(fig, path)


def plot_sweep(summary: Mapping[str, Any], scenario: Scenario, path: PathLike) -> Path:
    """RMSE against the swept value beside the Cramer-Rao bound, per model and parameter."""
    plt = pyplot()
    models = list(scenario.models)
    fig, axes = plt.subplots(1, len(models), figsize=(5 * len(models), 4), squeeze=False)
    values = [p["sweep_value"] for p in summary["points"]]
    param = scenario.sweep_parameter or ""
    for ax, m in zip(axes[0], models, strict=True):
        names = parameter_names(scenario, m)
        show = [n for n in names if n in ("skew_1", "radius", "arm", "radius_1", "arm_1",
                                          "marker_x")]
        for k, name in enumerate(show):
            pts = [p["models"][m]["parameters"][name] for p in summary["points"]]
            color = f"C{k}"
            unit = pts[0]["unit"]
            ax.plot(values, [q["rmse"] for q in pts], "o-", color=color,
                    label=f"{name} RMSE ({unit})")
            ax.plot(values, [q["crb"] for q in pts], "--", color=color,
                    label=f"{name} bound")
        ax.set_xlabel(f"{param} ({SWEEP_UNITS.get(param, '')})")
        ax.set_ylabel("error (deg or mm)")
        ax.set_yscale("log")
        ax.set_title(f"{_short(m)} model")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_png(fig, path)


def _parameter_table(point: Mapping[str, Any], model: str) -> Table:
    s = point["models"][model]
    recs = [{"parameter": p, "unit": v["unit"], "RMSE": v["rmse"], "bound": v["crb"],
             "RMSE/bound": v["rmse_over_crb"], "mean reported std": v["mean_reported_std"],
             "coverage 95 %": v["coverage_95"]} for p, v in s["parameters"].items()]
    caption = (f"{_short(model)} model: {s['ok']} of {s['robots']} robots reliable, "
               f"{s['unreliable']} unreliable, {s['failed']} failed")
    return Table.from_records(recs, caption=caption)


def write_page(results_dir: PathLike, scenario: Scenario, summary: Mapping[str, Any],
               figures: Sequence[tuple[str, str]], files: Sequence[str]) -> Path:
    """The folder's ``index.html`` (:mod:`calib.html`): scenario, tables, plots, files."""
    sections = [Section("Scenario", [Text(scenario.description or scenario.name),
                                     Table.from_mapping(scenario.as_dict())])]
    for point in summary["points"]:
        title = ("Results" if point["sweep_value"] is None else
                 f"{scenario.sweep_parameter} = {point['sweep_value']:g}")
        items: list[Any] = [_parameter_table(point, m) for m in point["models"]]
        odo = point["odometry"]
        items.append(Table(
            ["robot", "dead reckoning final (median, m)", "EKF final (median, m)",
             "dead reckoning improvement over nominal (median ratio)"],
            [[_short(r), odo["dr_final_median_m"][r], odo["ekf_final_median_m"][r],
              odo["dr_final_improvement"].get(r, math.nan) if r != "nominal" else 1.0]
             for r in ODOMETRY_ROBOTS],
            caption=f"held-out run, {point['robots']} robots, "
                    f"{point['seconds_per_robot']:.2f} s per robot"))
        sections.append(Section(title, items))
    sections.append(Section("Plots", [Figure(name, caption) for name, caption in figures]))
    sections.append(Section("Files", [Files(list(files))]))
    page = Page(f"Validation batch: {scenario.name}", sections,
                subtitle=f"{summary['robots']} robots")
    return write_index(results_dir, page)


# ---------------------------------------------------------------------------- entry point
@dataclass(frozen=True)
class BatchResult:
    """What :func:`run_validation` wrote and found.

    Attributes
    ----------
    results_dir : Path
    table : Path
        ``results.parquet`` (or ``results.csv`` without pyarrow).
    summary : dict
        The content of ``summary.json``.
    computed, resumed : int
        Robots computed now, and robots found done in the folder.
    files : list of Path
        Every file written beside the robot rows.
    """

    results_dir: Path
    table: Path
    summary: dict[str, Any]
    computed: int
    resumed: int
    files: list[Path]


def output_names(scenario: Scenario) -> list[str]:
    """Names (relative to the results folder) of the files a batch of ``scenario`` writes
    beside its ``robots/`` rows."""
    names = [BATCH_FILE, SUMMARY_FILE, RESULTS_PARQUET, RESULTS_CSV, "index.html",
             "normalised.png", "odometry.png"]
    points = scenario.points
    names += ["bound.png"] if scenario.sweep_parameter is None else \
        [f"bound_p{k}.png" for k in range(len(points))] + [f"sweep_{scenario.sweep_parameter}.png"]
    return names


def check_inputs_outside(results_dir: PathLike, scenario: Scenario,
                         inputs: Iterable[PathLike]) -> None:
    """Refuse a batch whose results folder would write over one of its inputs.

    An input (the scenario file) may lie in the results folder, but not where a batch writes:
    ``robots/`` or a name of :func:`output_names`.

    Raises
    ------
    InputError
        Naming the input.
    """
    out = Path(results_dir)
    targets = [out / n for n in output_names(scenario)]
    for item in inputs:
        f = Path(item)
        if not f.exists():
            continue
        if is_within(f, out / ROBOTS_DIR) or any(same_file(f, t) for t in targets if
                                                  t.exists()) or is_within(out, f):
            raise InputError(f"{f}: is an input of this command, and the batch in {out} would "
                             "write over it; move it out of the results folder")


def _unstarted_batch(out: Path) -> bool:
    """Whether ``out`` holds only what :func:`prepare_results_dir` writes before the first
    robot (its record and an empty ``robots/``, as a batch killed by SIGKILL leaves them)."""
    names = {p.name for p in out.iterdir() if not p.name.startswith(".omn-")}
    robots = out / ROBOTS_DIR
    return names == {BATCH_FILE, ROBOTS_DIR} and robots.is_dir() and not any(robots.iterdir())


def _remove_new_batch(out: Path, created: bool) -> None:
    """Remove what :func:`prepare_results_dir` made in a new results folder (its record and the
    empty ``robots/``; the folder too if this batch created it), when no robot is done."""
    robots = out / ROBOTS_DIR
    if robots.is_dir() and not any(robots.iterdir()):
        with contextlib.suppress(OSError):
            robots.rmdir()
    if not robots.exists():
        with contextlib.suppress(OSError):
            (out / BATCH_FILE).unlink()
        for stray in out.glob(".omn-*.tmp"):
            with contextlib.suppress(OSError):
                stray.unlink()
    if created:
        with contextlib.suppress(OSError):
            out.rmdir()


def run_validation(scenario: Scenario, n_robots: int, seed: int, results_dir: PathLike, *,
                   workers: int = 1, scheduler: str | None = None, resume: bool = False,
                   progress: BatchProgress | None = None, quiet: bool = False,
                   on_row: OnRow | None = None, inputs: Iterable[PathLike] = ()
                   ) -> BatchResult:
    """Run a validation batch into ``results_dir`` and write its table, summary, plots and page.

    Parameters
    ----------
    scenario : Scenario
        With or without a sweep.
    n_robots : int
        Robots per sweep point (>= 1).
    seed : int
        Batch seed (>= 0): robot ``i`` uses :func:`robot_seed` ``(seed, i)``.
    results_dir : path-like
        Created if missing; must be empty unless ``resume``.
    workers, scheduler
        Where the robots run (:func:`execute`).
    resume : bool
        Continue the batch already in ``results_dir`` (same scenario and seed), computing only
        the robots without a row file.
    progress : BatchProgress, optional
        Default: a bar on stderr unless ``quiet``.
    on_row : callable, optional
        Also called with each new row after it is written (tests use it to interrupt a batch).
    inputs : iterable of path-like
        Files the batch reads (its scenario file): none may be where the batch writes
        (:func:`check_inputs_outside`).

    Returns
    -------
    BatchResult

    Raises
    ------
    InputError
        For bad counts (beyond :data:`MAX_ROBOTS` and :data:`MAX_TASKS` too), robots that would
        not fit in memory (:func:`check_batch_memory`), an input where the batch writes, a
        results folder that is not empty without ``resume``, or one from another scenario or
        seed with it. A batch that fails (or is interrupted) before its first robot is done
        leaves no results folder behind (an existing folder as it was).
    """
    if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 1:
        raise InputError(f"robots must be a positive integer, got {n_robots!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    if scheduler is not None:
        parse_scheduler(scheduler)
    check_batch_size(scenario, n_robots)
    if scheduler is None:
        check_count(workers, MAX_LOCAL_WORKERS, "workers")
        check_batch_memory(scenario, n_robots * len(scenario.points), workers)
    out = Path(results_dir)
    check_inputs_outside(out, scenario, inputs)
    created = not out.exists()
    fresh = created or (out.is_dir() and not any(out.iterdir()))
    done = prepare_results_dir(out, scenario, seed, resume)
    for name in sorted(done):
        read_row(out / ROBOTS_DIR / name)  # each row whole and of its shape, before any work
    written = 0
    try:
        tasks = batch_tasks(scenario, n_robots)
        todo = [t for t in tasks if t.file_name not in done]
        bar = progress or BatchProgress(len(tasks), len(tasks) - len(todo), quiet=quiet)

        def keep(task: Task, row: dict[str, Any]) -> None:
            nonlocal written
            write_row(out, task, row)
            written += 1
            bar.advance(row_failed(row))
            if on_row is not None:
                on_row(task, row)

        execute(todo, seed, keep, workers, scheduler)
    except BaseException:
        if fresh and not written:
            _remove_new_batch(out, created)
        raise
    wanted = {t.file_name for t in tasks}
    rows = [r for r in read_rows(out)
            if Task(r["point"], None, scenario, r["robot"]).file_name in wanted]
    table = write_table(out, rows)
    summary = summarise_batch(rows, scenario)
    summary.update({"seed": seed, "robots_per_point": n_robots, "table": table.name})
    figures: list[tuple[str, str]] = []
    for k, point in enumerate(summary["points"]):
        sub = [r for r in rows if r["point"] == k]
        tag = "" if point["sweep_value"] is None else f"_p{k}"
        label = "" if point["sweep_value"] is None else \
            f" ({scenario.sweep_parameter} = {point['sweep_value']:g})"
        plot_bound(point, out / f"bound{tag}.png")
        figures.append((f"bound{tag}.png", f"RMSE over the bound and coverage{label}"))
        if k == 0 or scenario.sweep_parameter is None:
            plot_normalised(sub, point_scenario(scenario, k), out / "normalised.png")
            plot_odometry(sub, out / "odometry.png")
            figures += [("normalised.png", f"normalised errors{label}"),
                        ("odometry.png", f"held-out odometry{label}")]
    if scenario.sweep_parameter is not None:
        name = f"sweep_{scenario.sweep_parameter}.png"
        plot_sweep(summary, scenario, out / name)
        figures.insert(0, (name, f"error against {scenario.sweep_parameter}, beside the bound"))
    with atomic_write(out / SUMMARY_FILE) as fh:
        json.dump(to_json_types(summary, nonfinite="null"), fh, indent=2, allow_nan=False)
    page = write_page(out, scenario, summary, figures, [table.name, SUMMARY_FILE, BATCH_FILE])
    files = [table, out / SUMMARY_FILE, *[out / f for f, _ in figures], page]
    return BatchResult(out, table, summary, len(todo), len(tasks) - len(todo), files)


def point_scenario(scenario: Scenario, k: int) -> Scenario:
    """The scenario of sweep point ``k`` (the scenario itself without a sweep)."""
    return scenario.points[k][1]
