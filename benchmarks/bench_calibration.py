"""Calibration accuracy and speed on the standard synthetic scenario (issue 4).

OMR IV, true skews within +-3 deg, one r and one L within +-2 %, one exciting run, 100 Hz encoders
at 28 000 ticks/rev, 100 Hz mocap with 0.5 mm / 0.1 deg noise, 1 % white slip per 1 kHz step.
Prints per-estimator RMSE over seeds beside the Cramer-Rao bound, the ratio of reported to
empirical spread, and calibration times for 1, 2, 4 and 8 minute logs.

    python benchmarks/bench_calibration.py [--seeds 50] [--duration 120] [--no-speed]
        [--estimators graph lsq windowed]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import least_squares

from calib.estimate import ESTIMATORS, EstimationOptions, calibrate
from calib.estimate.api import initial_guess
from calib.estimate.lsq import Objective
from calib.estimate.problem import prepare_runs
from calib.robot import Robot
from sim.validation import REPORT_NAMES, run_seed, standard_scenario, summarise

NOMINAL = Robot.nominal_omr4()


def scenario(seed: int, duration: float, slip: float = 0.01):
    _, truth, res = standard_scenario(seed, duration, slip)
    return truth, res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--no-speed", action="store_true")
    ap.add_argument("--speed-only", action="store_true", help="skip the seeds")
    ap.add_argument("--quick", action="store_true", help="5 seeds, 60 s")
    ap.add_argument("--estimators", nargs="+", choices=ESTIMATORS, default=list(ESTIMATORS),
                    help="back ends of the accuracy study (graph and lsq give the ratio)")
    a = ap.parse_args()
    if a.quick:
        a.seeds, a.duration = 5, 60.0
    if a.speed_only:
        fd_baseline()
        speed()
        return
    results = {}
    for est in a.estimators:
        outcomes = []
        for seed in range(a.seeds):
            outcomes.append(run_seed(seed, a.duration, est))
            print(f"{est} seed {seed}: {outcomes[-1].seconds:.1f} s", flush=True)
        results[est] = (summarise(outcomes), float(np.mean([o.seconds for o in outcomes])))
    print(f"\n{a.seeds} seeds, {a.duration:.0f} s runs")
    print(f"{'':12}" + "".join(f"{n:>13}" for n in REPORT_NAMES))
    first = next(iter(results.values()))[0]
    print(f"{'CRB std':12}" + "".join(f"{v:13.5f}" for v in first["crb"]))
    for est, (s, secs) in results.items():
        print(f"{est + ' RMSE':12}" + "".join(f"{v:13.5f}" for v in s["rmse"]))
        print(f"{'  /CRB':12}" + "".join(f"{v:13.2f}" for v in s["rmse_over_crb"]))
        print(f"{'  rep/emp':12}" + "".join(f"{v:13.2f}" for v in s["reported_over_empirical"]))
        print(f"  mean time {secs:.2f} s")
    if {"graph", "lsq"} <= results.keys():
        ratio = results["lsq"][0]["rmse"] / results["graph"][0]["rmse"]
        print(f"{'lsq/graph':12}" + "".join(f"{v:13.2f}" for v in ratio))
    if a.no_speed:
        return
    fd_baseline()
    speed()


def speed(repeats: int = 3) -> None:
    """Calibration time of 1, 2, 4 and 8 minute logs (graph), best of ``repeats``."""
    print(f"\nspeed (graph), one run per length, best of {repeats}")
    base = None
    for minutes in (1, 2, 4, 8):
        _, res = scenario(100 + minutes, 60.0 * minutes)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            calibrate([res.log], NOMINAL, EstimationOptions(), "graph")
            times.append(time.perf_counter() - t0)
        dt = min(times)
        base = base or dt
        print(f"  {minutes} min: {dt:7.2f} s  ({dt / base:.1f}x the 1 min log)")


def fd_baseline(max_nfev: int = 100) -> None:
    """The graph's objective on a 2 minute log, scipy least_squares with FD Jacobian vs ours.

    The baseline minimises :class:`calib.estimate.lsq.Objective` (the factor graph's objective
    over calibration and poses, the whitening frozen at the start) with a finite-difference
    Jacobian on its sparsity pattern, as one would without analytic Jacobians.
    """
    truth, res = scenario(202, 120.0)
    opts = EstimationOptions(loss="huber")
    t0 = time.perf_counter()
    ours = calibrate([res.log], NOMINAL, opts, "graph")
    t_ours = time.perf_counter() - t0
    runs, layout = prepare_runs([res.log], NOMINAL, opts)
    p0 = initial_guess(runs, layout, NOMINAL)
    obj = Objective(runs, layout, p0, NOMINAL.beta, opts)
    z0 = obj.initial(p0)
    sparsity = obj.sparsity(z0)
    t0 = time.perf_counter()
    fd = least_squares(obj.residuals, z0, jac="2-point", jac_sparsity=sparsity,
                       loss="huber", f_scale=opts.robust_k, method="trf", tr_solver="lsmr",
                       x_scale="jac", max_nfev=max_nfev)
    t_fd = time.perf_counter() - t0
    scale = np.array([1, 1, 1, 1 / 0.04, 1 / 0.2])
    e_ours = np.linalg.norm((ours.solution.p - truth.params("shared")) * scale)
    e_fd = np.linalg.norm((fd.x[: layout.size] - truth.params("shared")) * scale)
    print("\n2 min log, same objective (Huber):")
    print(f"  graph (analytic, GTSAM): {t_ours:8.2f} s, cost {ours.solution.cost:.6g}, "
          f"relative parameter error {e_ours:.2e}")
    print(f"  scipy FD + sparsity:     {t_fd:8.2f} s, cost {fd.cost:.6g}, "
          f"relative parameter error {e_fd:.2e}, {fd.nfev} evaluations, status {fd.status} "
          f"({fd.message})")
    print(f"  ratio: {t_fd / t_ours:.1f}x"
          + ("" if fd.status > 0 else " (a lower bound: the baseline stopped unconverged)"))


if __name__ == "__main__":
    main()
