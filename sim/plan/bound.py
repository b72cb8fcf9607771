"""The Cramer-Rao bound of planned runs (:func:`plan_bound`, :func:`fixes_bound`), what it
predicts (:class:`Plan`) and the objective the search minimises."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from calib import kinematics
from calib.errors import EstimateUnreliable, InputError
from calib.estimate import EstimationOptions, cramer_rao_bound
from calib.estimate.identifiability import natural_scale
from calib.estimate.problem import Layout, as_fixes
from calib.robot import Robot
from calib.runlog import RunLog
from calib.types import Array
from sim.kinematic import SlipSettings
from sim.plan.limits import PlanLimits
from sim.plan.motion import PlannedRun
from sim.plan.noise import PlanNoise, check_gyro
from sim.sensors import (
    simulate_run,
)

#: Report units of the shared model's parameters: name -> (unit suffix, factor from rad / m).
_UNITS = {"skew": ("deg", math.degrees(1.0)), "radius": ("m", 1.0), "arm": ("m", 1.0)}


# --------------------------------------------------------------------------- bounds
def noise_free_run(robot: Robot, run: PlannedRun, noise: PlanNoise, reference: str,
                   step_hz: float = 1000.0) -> tuple[RunLog, Array]:
    """The log a plan's run gives without noise (the bound's linearisation point).

    Parameters
    ----------
    robot : Robot
        Both the nominal and the true robot.
    run : PlannedRun
    noise : PlanNoise
        Rates of the sensors.
    reference : {"mocap", "fixes"}
        ``fixes`` keeps only the first and the last ground-truth pose.
    step_hz : float
        Integration rate of the simulator.

    Returns
    -------
    log : RunLog
    true_poses : ndarray, shape (M, 3)
        True base poses at the ground-truth stamps.
    """
    res = simulate_run(robot, robot, run.trajectory, run.duration_s, np.random.default_rng(0),
                       noise.sensors(reference, noisy=False), SlipSettings(), step_hz=step_hz,
                       name=run.name)
    log, poses = res.log, res.truth_pose
    if reference == "fixes":
        log, poses = ends_only(log), poses[[0, -1]]
    return log, poses


def ends_only(log: RunLog) -> RunLog:
    """The run with only its first and last ground-truth pose (start and end fixes)."""
    if log.gt_t.size < 2:
        raise InputError(f"run {log.name!r} needs at least two ground-truth poses")
    idx = [0, log.gt_t.size - 1]
    return replace(log, gt_t=log.gt_t[idx], gt_pose=log.gt_pose[idx])


def fixes_bound(logs: Sequence[RunLog], truth: Robot, options: EstimationOptions,
                true_poses: Sequence[Array]) -> tuple[Array, tuple[str, ...]]:
    """Cramer-Rao bound of a calibration on runs with start and end fixes only.

    :func:`calib.estimate.cramer_rao_bound` on the runs declared as pose fixes
    (:func:`calib.estimate.problem.as_fixes`): with two poses per run the graph has one odometry
    factor over the whole run (its noise propagated over every encoder increment) and two pose
    priors at the fix noise (``options.noise``'s mocap fields). With ``options.gyro`` (and
    gyro samples in the logs) it has pose variables at knots between the fixes, tied by the
    gyro's heading change, and the gyro's scale error and one bias per run after the model
    parameters.

    Returns
    -------
    covariance : ndarray, shape (P, P)
        Skews in rad, lengths in m.
    names : tuple of str

    Raises
    ------
    EstimateUnreliable
        If the graph back end finds the system singular (:func:`cramer_rao_bound` names it).
    """
    return cramer_rao_bound([as_fixes(lg) for lg in logs], truth, options, true_poses)


def plan_bound(robot: Robot, runs: Sequence[PlannedRun], noise: PlanNoise, reference: str,
               step_hz: float = 200.0, *, model_only: bool = True
               ) -> tuple[Array, tuple[str, ...]]:
    """Cramer-Rao bound (covariance, rad and m) of a plan's runs at the nominal robot.

    ``step_hz`` is the simulator's integration rate for the noise-free logs; without slip the
    motion is exact arcs of a smooth command, and 200 Hz gives the bound of 1 kHz to 1e-6.

    With a gyro (``noise.gyro_sigma_radps``, fixes only) the bound also has the gyro's scale
    error and a bias per run, which the calibration estimates as well: ``model_only`` (the
    default) returns the block of the model parameters (the bound with those nuisance
    parameters unknown, i.e. marginalised), else the full bound.

    Returns
    -------
    covariance : ndarray, shape (P, P)
        ``P`` = 5 model parameters (shared model), or with ``model_only=False`` those and the
        nuisance entries after them (:func:`calib.estimate.cramer_rao_bound`'s order).
    names : tuple of str
    """
    check_gyro(reference, noise)
    pairs = [noise_free_run(robot, r, noise, reference, step_hz) for r in runs]
    logs, poses = [p[0] for p in pairs], [p[1] for p in pairs]
    options = noise.options(reference)
    try:
        if reference == "mocap":
            cov, names = cramer_rao_bound(logs, robot, options, poses)
        else:
            cov, names = fixes_bound(logs, robot, options, poses)
    except np.linalg.LinAlgError as exc:
        raise EstimateUnreliable(f"the bound of these runs is singular ({exc}): this motion "
                                 "and noise cannot determine the calibration") from None
    return model_block(cov, names) if model_only else (cov, names)


#: A plan whose predicted std of a parameter exceeds this many natural units (0.01 rad of
#: skew, 1 % of radius or arm: :mod:`calib.estimate.identifiability`) cannot determine the
#: calibration. Looser than calibrate's one unit: a plan of two short runs (skews to about
#: 3 units) is still a plan to lengthen, while a degenerate one is off by 1000s of units.
MAX_NATURAL_STD = 10.0


def check_determined(plan: Plan) -> None:
    """Refuse a plan that cannot determine the calibration (exit code 1).

    Raises
    ------
    EstimateUnreliable
        If a parameter's predicted std exceeds :data:`MAX_NATURAL_STD` natural units, naming
        each such parameter with its std.
    """
    layout = Layout(kinematics.ParamModel.named("shared", plan.robot.n_wheels), False, 0, ())
    if tuple(layout.names) != tuple(plan.names):
        raise InputError(f"a plan of the shared model's parameters, got {plan.names}")
    scale = natural_scale(layout, plan.robot.params("shared"))
    std = plan.std
    bad = [(n, s, u) for n, s, u in zip(plan.names, std, scale, strict=True)
           if not (np.isfinite(s) and s <= MAX_NATURAL_STD * u)]
    if not bad:
        return
    report = plan.std_report()
    shown = ", ".join(f"{k} {v:.3g}" for k, v in report.items()
                      if k.rsplit("_", 1)[0] in {n for n, _, _ in bad})
    raise EstimateUnreliable(
        f"this {plan.reference} plan cannot determine the calibration: predicted std {shown} "
        f"(more than {MAX_NATURAL_STD:g} natural units: 0.01 rad of skew, 1 % of radius or "
        "arm); check --max-extent, the limits and the noise")


#: Name prefixes of the bound's entries that are not calibration parameters.
_NUISANCE_PREFIXES = ("marker_", "clock_", "gyro_")


def is_model_parameter(name: str) -> bool:
    """Whether a bound entry is a calibration parameter (not a gyro, clock or marker entry)."""
    return not name.startswith(_NUISANCE_PREFIXES)


def model_block(cov: Array, names: Sequence[str]) -> tuple[Array, tuple[str, ...]]:
    """The model parameters' block of a bound (their bound with the other entries unknown).

    Parameters
    ----------
    cov : ndarray, shape (P, P)
    names : sequence of str, length P

    Returns
    -------
    covariance : ndarray, shape (M, M)
        Rows and columns of the ``M`` model parameters (:func:`is_model_parameter`).
    names : tuple of str
    """
    idx = [i for i, n in enumerate(names) if is_model_parameter(n)]
    c = np.asarray(cov, dtype=float)
    return c[np.ix_(idx, idx)], tuple(names[i] for i in idx)


def gyro_comparison(robot: Robot, runs: Sequence[PlannedRun], noise: PlanNoise,
                    reference: str, step_hz: float = 200.0
                    ) -> tuple[Array, tuple[str, ...], dict[str, Any]]:
    """The bound of a plan's runs and, with a gyro, what the gyro buys.

    Parameters
    ----------
    robot : Robot
    runs : sequence of PlannedRun
    noise : PlanNoise
    reference : {"mocap", "fixes"}
    step_hz : float
        See :func:`plan_bound`.

    Returns
    -------
    covariance : ndarray, shape (5, 5)
        The bound of the model parameters (with the gyro if ``noise`` has one), rad and m.
    names : tuple of str
    gyro : dict
        Empty without a gyro; else ``std_same_runs`` (list, the same runs' bound without the
        gyro, rad and m, in ``names``' order: one more bound) and ``nuisance_std`` (name ->
        std of each of the gyro's own entries in its unit: the scale error dimensionless, each
        run's bias rad/s).
    """
    cov, names = plan_bound(robot, runs, noise, reference, step_hz, model_only=False)
    mcov, mnames = model_block(cov, names)
    if not noise.gyro:
        return mcov, mnames, {}
    c0, n0 = plan_bound(robot, runs, noise.without_gyro(), reference, step_hz)
    assert n0 == mnames
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    info = {"std_same_runs": np.sqrt(np.maximum(np.diag(c0), 0.0)).tolist(),
            "nuisance_std": {n: float(v) for n, v in zip(names, std, strict=True)
                             if not is_model_parameter(n)}}
    return mcov, mnames, info


def report_std(cov: Array, names: Sequence[str]) -> dict[str, float]:
    """Standard deviations in report units: ``skew_1_deg``, ..., ``radius_m``, ``arm_m``."""
    std = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out: dict[str, float] = {}
    for name, s in zip(names, std, strict=True):
        base = name.split("_")[0]
        unit, factor = _UNITS.get(base, ("", 1.0))
        out[f"{name}_{unit}" if unit else name] = float(s * factor)
    return out


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class Plan:
    """A planned calibration motion and what it promises.

    Attributes
    ----------
    reference : {"mocap", "fixes"}
    robot : Robot
        The nominal robot it was planned for.
    runs : tuple of PlannedRun
    limits : PlanLimits
    noise : PlanNoise
    covariance : ndarray, shape (P, P)
        Cramer-Rao bound of the ``P`` = 5 model parameters at the nominal robot (rad, m); with
        a gyro, with its scale error and biases unknown (:func:`model_block`).
    names : tuple of str
    pattern : ndarray
        The optimised search vector (mocap: ``[rotation_rad, step_rad, turns, ...]`` of
        :func:`pattern_waypoints`, turns in whole turns; fixes: rows ``[body_dir_rad,
        turn_frac]``, one per run, of :func:`line_waypoints`).
    baseline : dict
        Name, bound (``std``, rad and m) and peak demands of the comparison motion (mocap:
        ``exciting`` at the same duration), or empty.
    evaluations : int
        Bounds computed by the optimiser.
    gyro : dict
        Empty without a gyro; else what :func:`gyro_comparison` returns: ``std_same_runs``,
        the same runs' bound without the gyro (rad and m, in ``names``' order), and
        ``nuisance_std``, the std of the gyro's own entries (scale error, each run's bias in
        rad/s, ...).
    without_gyro : Plan or None
        With a gyro, the plan optimised without it (same budget and seed), for
        :meth:`ratio_to_no_gyro`; None without a gyro or when not compared.
    """

    reference: str
    robot: Robot
    runs: tuple[PlannedRun, ...]
    limits: PlanLimits
    noise: PlanNoise
    covariance: Array
    names: tuple[str, ...]
    pattern: Array
    baseline: Mapping[str, Any] = field(default_factory=dict)
    evaluations: int = 0
    gyro: Mapping[str, Any] = field(default_factory=dict)
    without_gyro: Plan | None = None

    @property
    def duration_s(self) -> float:
        """Total length of the runs, s."""
        return float(sum(r.duration_s for r in self.runs))

    @property
    def std(self) -> Array:
        """Predicted standard deviations (rad, m), shape (P,)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    def std_report(self) -> dict[str, float]:
        """Predicted standard deviations in report units (:func:`report_std`)."""
        return report_std(self.covariance, self.names)

    def ratio_to_baseline(self) -> dict[str, float]:
        """Predicted std over the baseline's, per parameter (empty without a baseline)."""
        if "std" not in self.baseline:
            return {}
        base = np.asarray(self.baseline["std"], dtype=float)
        return dict(zip(self.names, map(float, self.std / base), strict=True))

    def std_same_runs_without_gyro(self) -> Array | None:
        """These runs' predicted std without the gyro (rad, m), shape (P,); None without one."""
        if "std_same_runs" not in self.gyro:
            return None
        return np.asarray(self.gyro["std_same_runs"], dtype=float)

    def ratio_to_no_gyro(self) -> dict[str, float]:
        """Predicted std over that of the plan made without the gyro: what the gyro buys.

        Per parameter; empty without a gyro (or without that plan).
        """
        if self.without_gyro is None:
            return {}
        return dict(zip(self.names, map(float, self.std / self.without_gyro.std), strict=True))

    def ratio_to_same_runs_without_gyro(self) -> dict[str, float]:
        """Predicted std over that of these runs without the gyro (how much they rely on it)."""
        base = self.std_same_runs_without_gyro()
        if base is None:
            return {}
        return dict(zip(self.names, map(float, self.std / base), strict=True))


def objective(cov: Array, names: Sequence[str] | None = None) -> float:
    """Mean log standard deviation: log of the geometric mean of the parameter std.

    Parameters
    ----------
    cov : ndarray, shape (P, P)
        A bound (rad, m).
    names : sequence of str, optional
        Its entry names: then only the model parameters count (:func:`model_block`), not a
        gyro's nuisance entries. Without names every entry counts.
    """
    if names is not None:
        cov = model_block(cov, names)[0]
    d = np.diag(cov)
    if not np.all(np.isfinite(d)) or np.any(d <= 0):
        return float("inf")
    return float(0.5 * np.mean(np.log(d)))


