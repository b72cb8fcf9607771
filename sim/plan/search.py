"""The search for a plan: Nelder-Mead over mocap patterns (:func:`plan_mocap`) and over the
directions and turns of fixes runs (:func:`plan_fixes`), and a plan lengthened to meet a
target std (:func:`plan_for_target`)."""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.optimize import minimize

from calib.errors import EstimateUnreliable, InputError
from calib.robot import Robot
from calib.types import Array
from sim.plan.bound import Plan, check_determined, gyro_comparison, objective, plan_bound
from sim.plan.limits import PlanLimits, check_plan_size, motion_peaks, positive_duration
from sim.plan.motion import PlannedRun, line_waypoints, pattern_waypoints
from sim.plan.noise import PlanNoise, check_gyro
from sim.trajectories import Trajectory, exciting

#: Starting patterns of the mocap search: the turns (in whole turns) of successive chords of the
#: inscribed triangle. Two turns keep the heading; 5/3 turns rotate it by 240 deg per cycle,
#: which hands each wheel's chord to the next wheel (a 120-degree robot looks the same).
_MOCAP_STARTS = ((2, 0, 0, 0), (5 / 3, 0, 0, 0), (2, 0, 0, -2, 0, 0), (2, 0, 0, 0, -2, 0, 0, 0))


def _mocap_start(robot: Robot, turns: Sequence[float]) -> Array:
    """Search vector ``[rotation, step_1, turns_1, ...]`` of a triangle pattern with turns."""
    rows = [[2.0 * math.pi / 3.0, float(m)] for m in turns]
    return np.concatenate([[float(robot.beta[0])], np.ravel(rows)])


def _mocap_pattern(x: Array) -> tuple[float, Array]:
    """Rotation and pattern rows ``[step_rad, turn_rad]`` of a search vector (turns in turns)."""
    rows = x[1:].reshape(-1, 2) * np.array([1.0, 2.0 * math.pi])
    return float(x[0]), rows


def _fixes_initial(n_runs: int) -> Array:
    """A start for the fixes runs: lines in directions spread over a half turn, half turning."""
    rows = []
    for i in range(n_runs):
        turning = i % 2 == 1
        rows.append([math.pi * i / n_runs, (0.8 if (i // 2) % 2 == 0 else -0.8) if turning
                     else 0.0])
    return np.array(rows)


def _optimise(fun: Callable[[Array], float], x0: Array, rng: np.random.Generator,
              max_evals: int, restarts: int) -> tuple[Array, float, int]:
    """Nelder-Mead from ``x0`` and from ``restarts`` random perturbations of the best point.

    The budget ``max_evals`` is shared among the starts; a start whose share cannot pay for its
    first simplex is skipped. Returns the best point, its value and the evaluations made (which
    may exceed a share by the few evaluations of Nelder-Mead's last iteration).
    """
    best_x, best_f = x0.copy(), fun(x0)
    evals = 1
    budget = max(max_evals - 1, 0)
    starts = [x0] + [None] * restarts
    for k, start in enumerate(starts):
        share = budget // (len(starts) - k)
        if share < x0.size + 1:  # not even one simplex: keep the best so far
            continue
        if start is None:
            start = best_x + rng.normal(0.0, 0.3, size=best_x.shape)
        res = minimize(fun, start, method="Nelder-Mead",
                       options={"maxfev": share, "xatol": 1e-3, "fatol": 1e-4,
                                "initial_simplex": _simplex(start, 0.25)})
        budget -= int(res.nfev)
        evals += int(res.nfev)
        if res.fun < best_f:
            best_x, best_f = np.asarray(res.x, dtype=float), float(res.fun)
    return best_x, best_f, evals


def _simplex(x0: Array, step: float) -> Array:
    n = x0.size
    sim = np.tile(x0, (n + 1, 1))
    for i in range(n):
        sim[i + 1, i] += step
    return sim


def plan_mocap(robot: Robot, duration_s: float, limits: PlanLimits,
               noise: PlanNoise | None = None, rng: np.random.Generator | None = None, *,
               max_evals: int = 300, restarts: int = 1,
               search_duration_s: float | None = None, baseline: bool = True,
               determined: bool = True, log: Callable[[str], None] = lambda m: None) -> Plan:
    """Plan one mocap excitation of ``duration_s`` that minimises the bound within the limits.

    The search vector is the pattern of :func:`pattern_waypoints` (its rotation, then a step
    round the disc and a turn per chord). The search starts from the best of a few triangle
    patterns (straight chords across each wheel, and chords that turn twice round while they
    drive) and runs Nelder-Mead on :func:`objective`.

    Parameters
    ----------
    robot : Robot
        Nominal robot.
    duration_s : float
        Length of the run, s.
    limits : PlanLimits
    noise : PlanNoise, optional
    rng : numpy.random.Generator, optional
        Restarts of the optimiser and the baseline's ``exciting`` draw (default seed 0).
    max_evals : int
        Bounds the optimiser may compute.
    restarts : int
        Random restarts after the first Nelder-Mead run.
    search_duration_s : float, optional
        Duration the pattern is optimised at (default ``min(duration_s, 60)``); the bound of a
        repeated pattern scales about as ``1 / duration`` (:func:`target_factor`).
    baseline : bool
        Also bound ``exciting`` (drawn from ``rng``) at the same duration, for
        :meth:`Plan.ratio_to_baseline`.
    determined : bool
        Refuse a plan that cannot determine the calibration (:func:`check_determined`).
    log : callable
        Receives progress lines.

    Returns
    -------
    Plan

    Raises
    ------
    InputError
        For a plan too large to compute (:func:`check_plan_size`).
    EstimateUnreliable
        With ``determined``, for a plan that cannot determine the calibration.
    """
    noise = noise or PlanNoise()
    check_gyro("mocap", noise)
    rng = rng or np.random.default_rng(0)
    d = positive_duration(duration_s)
    d_search = min(d, 60.0) if search_duration_s is None else positive_duration(
        search_duration_s)
    check_plan_size("mocap", max(d, d_search), noise, max_evals=max_evals)

    def runs_for(x: Array, dur: float) -> tuple[PlannedRun, ...]:
        rot, rows = _mocap_pattern(x)
        wp, acc = pattern_waypoints(robot, rows, dur, limits, rot)
        return (PlannedRun.make("run_01", wp, acc, dur),)

    def fun(x: Array) -> float:
        try:
            cov, names = plan_bound(robot, runs_for(x, d_search), noise, "mocap")
        except (InputError, EstimateUnreliable, RuntimeError):
            return float("inf")
        return objective(cov, names)

    starts = [_mocap_start(robot, m) for m in _MOCAP_STARTS]
    scores = [fun(x) for x in starts]
    x0 = starts[int(np.argmin(scores))]
    log(f"plan: optimising a {(x0.size - 1) // 2}-chord pattern at {d_search:g} s "
        f"(up to {max_evals} bounds)")
    x, _, evals = _optimise(fun, x0, rng, max(max_evals - len(starts), 0), restarts)
    runs = runs_for(x, d)
    cov, names = plan_bound(robot, runs, noise, "mocap")
    base: dict[str, Any] = {}
    if baseline:
        base = baseline_bound(robot, exciting(rng, d), d, noise)
    plan = Plan("mocap", robot, runs, limits, noise, cov, names, x, base, evals + len(starts))
    if determined:
        check_determined(plan)
    return plan


def baseline_bound(robot: Robot, trajectory: Trajectory, duration_s: float,
                   noise: PlanNoise) -> dict[str, Any]:
    """Bound and peak demands of a comparison motion (mocap reference)."""
    run = PlannedRun(trajectory.name, np.zeros((0, 4)), 0.0, trajectory, duration_s)
    cov, _ = plan_bound(robot, [run], noise, "mocap")
    pk = motion_peaks(trajectory, robot)
    return {"name": trajectory.name, "std": np.sqrt(np.diag(cov)).tolist(),
            "peaks": {k: float(v) for k, v in vars(pk).items()}}


def plan_fixes(robot: Robot, n_runs: int, max_run_s: float, limits: PlanLimits,
               noise: PlanNoise | None = None, rng: np.random.Generator | None = None, *,
               max_evals: int = 300, restarts: int = 1, compare_without_gyro: bool = True,
               determined: bool = True, log: Callable[[str], None] = lambda m: None) -> Plan:
    """Plan ``n_runs`` open runs between pose fixes that minimise the bound within the limits.

    Parameters
    ----------
    robot : Robot
    n_runs : int
        Number of runs (each needs a start and an end mark).
    max_run_s : float
        Longest run, s.
    limits : PlanLimits
        ``max_extent_m`` is the longest distance from a run's start to its end mark.
    noise : PlanNoise, optional
    rng : numpy.random.Generator, optional
    max_evals, restarts : int
        Optimiser budget (see :func:`plan_mocap`).
    compare_without_gyro : bool
        With a gyro, also plan without it (the same budget, from the same state of ``rng``:
        the plan ``noise.without_gyro()`` gives), for :meth:`Plan.ratio_to_no_gyro`. With
        it the plan takes about twice as long (a bound with the gyro costs about 1.6x one
        without).
    determined : bool
        Refuse a plan that cannot determine the calibration (:func:`check_determined`).
    log : callable

    Returns
    -------
    Plan
        No baseline. With a gyro (``noise.gyro_sigma_radps``) the runs are optimised for the
        bound with the gyro (model parameters only, the gyro's scale error and biases
        unknown); :attr:`Plan.gyro` holds the same runs' bound without it (one more bound)
        and :attr:`Plan.without_gyro` the plan made without it.
    """
    noise = noise or PlanNoise()
    rng = rng or np.random.default_rng(0)
    if int(n_runs) != n_runs or n_runs < 2:
        raise InputError(f"the number of runs must be an integer >= 2, got {n_runs!r}")
    run_s = positive_duration(max_run_s)
    check_plan_size("fixes", run_s, noise, n_runs=int(n_runs), max_evals=max_evals)
    rng_without = copy.deepcopy(rng) if noise.gyro and compare_without_gyro else None

    def runs_for(x: Array) -> tuple[PlannedRun, ...]:
        out = []
        for i, (direction, frac) in enumerate(x.reshape(-1, 2)):
            rows, acc = line_waypoints(robot, float(direction), float(frac), limits, run_s)
            out.append(PlannedRun.make(f"run_{i + 1:02d}", rows, acc))
        return tuple(out)

    def fun(x: Array) -> float:
        try:
            cov, names = plan_bound(robot, runs_for(x), noise, "fixes")
        except (InputError, EstimateUnreliable, RuntimeError):
            return float("inf")
        return objective(cov, names)

    x0 = _fixes_initial(int(n_runs)).ravel()
    log(f"plan: optimising {n_runs} open runs (up to {max_evals} bounds"
        + (", with the gyro)" if noise.gyro else ")"))
    x, _, evals = _optimise(fun, x0, rng, max_evals, restarts)
    runs = runs_for(x)
    cov, names, gyro = gyro_comparison(robot, runs, noise, "fixes")
    without = None
    if rng_without is not None:
        log("plan: the same search without the gyro, to compare")
        without = plan_fixes(robot, n_runs, max_run_s, limits, noise.without_gyro(),
                             rng_without, max_evals=max_evals, restarts=restarts,
                             determined=False, log=log)
    plan = Plan("fixes", robot, runs, limits, noise, cov, names, x.reshape(-1, 2), {}, evals,
                gyro, without)
    if determined:
        check_determined(plan)
    return plan


def replan_duration(plan: Plan, duration_s: float) -> Plan:
    """A mocap plan's pattern driven for another duration, with its bound recomputed."""
    if plan.reference != "mocap":
        raise InputError("only a mocap plan has a duration to change; repeat the runs of a "
                         "fixes plan (repeat_runs)")
    d = positive_duration(duration_s)
    rot, rows = _mocap_pattern(plan.pattern)
    wp, acc = pattern_waypoints(plan.robot, rows, d, plan.limits, rot)
    runs = (PlannedRun.make("run_01", wp, acc, d),)
    cov, names = plan_bound(plan.robot, runs, plan.noise, "mocap")
    return replace(plan, runs=runs, covariance=cov, names=names)


def repeat_runs(plan: Plan, times: int) -> Plan:
    """A fixes plan with its set of runs driven ``times`` times, with its bound recomputed.

    With a gyro the bounds without it (these runs, and the plan made without it, repeated as
    often) are recomputed too (the gyro's scale error is shared by all runs, so the bound with
    it does not scale exactly as ``1 / times``).
    """
    if int(times) != times or times < 1:
        raise InputError(f"times must be a positive integer, got {times!r}")
    base = plan.runs
    runs = tuple(PlannedRun.make(f"run_{k + 1:02d}", r.waypoints, r.accel_mps2, r.duration_s)
                 for k, r in enumerate(list(base) * int(times)))
    cov, names, gyro = gyro_comparison(plan.robot, runs, plan.noise, plan.reference)
    without = None if plan.without_gyro is None else repeat_runs(plan.without_gyro, times)
    return replace(plan, runs=runs, covariance=cov, names=names, gyro=gyro,
                   without_gyro=without)


def plan_for_target(plan: Plan, target: Mapping[str, float], max_duration_s: float = 1800.0,
                    log: Callable[[str], None] = lambda m: None) -> tuple[Plan, float]:
    """Lengthen a plan until its bound meets a target standard deviation.

    The bound of a repeated motion scales about as ``1 / duration`` (exactly so for repeated
    independent fixes runs; for the mocap pattern the variance halves to within about 20 % per
    doubling, the rest from where the last segment is cut): the duration is scaled by
    :func:`target_factor`, the bound recomputed there, and the scaling repeated (at most four
    times) until the target is met.

    Parameters
    ----------
    plan : Plan
    target : mapping
        From :func:`parse_target`.
    max_duration_s : float
        Longest total motion to plan, s.
    log : callable

    Returns
    -------
    plan : Plan
        The plan meeting the target (``plan`` itself if it already does).
    time_s : float
        Its total motion time, s.

    Raises
    ------
    EstimateUnreliable
        If the target needs more than ``max_duration_s`` (exit code 1), naming the time it
        would need.
    """
    current = plan
    for _ in range(5):
        factor = target_factor(current.std_report(), target)
        if factor <= 1.0:
            return current, current.duration_s
        need = current.duration_s * factor
        if need > max_duration_s:
            raise EstimateUnreliable(
                f"the target needs about {need:.0f} s of this motion (the bound scales as "
                f"1 / duration), more than the {max_duration_s:g} s allowed: relax the target "
                "or allow a longer plan")
        if current.reference == "mocap":
            current = replan_duration(current, math.ceil(need * 1.02))
        else:
            times = math.ceil(factor * len(current.runs) / len(plan.runs) - 1e-9)
            current = repeat_runs(plan, max(times, 2))
        log(f"plan: {current.duration_s:.0f} s of motion for the target")
    if target_factor(current.std_report(), target) > 1.0:
        raise EstimateUnreliable("the bound did not reach the target when the plan was "
                                 "lengthened; relax the target")
    return current, current.duration_s


def target_factor(std_report: Mapping[str, float], target: Mapping[str, float]) -> float:
    """How many times longer the motion must last to meet the target (bound ~ 1 / duration).

    Returns ``max_k (std_k / target_k)^2`` over the parameters the target names.
    """
    factor = 0.0
    for key, want in target.items():
        if key == "skew_deg":
            have = [v for k, v in std_report.items() if re.fullmatch(r"skew_\d+_deg", k)]
        else:
            have = [std_report[key]] if key in std_report else []
        if not have:
            raise InputError(f"--target-std {key}: the plan has no such parameter "
                             f"(it has {', '.join(std_report)})")
        factor = max(factor, max(have) ** 2 / want**2)
    return factor
