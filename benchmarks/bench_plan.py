"""``omnical plan``: the issue-10 figures of planned calibration motions.

Mocap. For each of five draws of today's ``exciting`` trajectory (60 s), the planner gets that
draw's own peak wheel speed and acceleration as limits (and its 1.5 m extent bound) and plans an
excitation of the same length; the benchmark prints the ratio of the planned bound (std) to the
draw's for the three skews, the radius and the arm, their geometric mean and the largest.
Then 30 seeds of the standard scenario (true skews within +-3 deg, radius and arm within
+-2 %, 0.5 mm / 0.1 deg mocap at 100 Hz, 1 % slip) drive the first plan: the empirical RMSE of
``calibrate`` over the predicted standard deviation, and the reported over the empirical spread.

Fixes. Eight open runs of at most 60 s planned within OMR IV's drive-train limits and a 4 m
floor, start and end poses measured at 2 mm / 0.5 deg. Over 30 simulated robots: RMSE over the
bound, reported (with and without the graph's run-to-run inflation) over the empirical spread,
and the dead-reckoning error (evo APE, translation RMSE) on held-out runs (a UMBmark square in
both directions and a 60 s ``exciting`` run) of the nominal robot, the fixes calibration and a
mocap calibration of the same robot on the planned 60 s excitation. The fixes are fitted by
``calibrate`` (graph) on the runs declared as pose fixes.

Last, the scaling the ``--target-std`` time rests on: the variance of the mocap plan at twice
the duration, and of the fixes plan with its runs driven twice, over the variance at one.

    python benchmarks/bench_plan.py [--seeds 30] [--draws 5] [--evals 300] [--quick]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from calib.estimate import calibrate
from calib.estimate.problem import as_fixes
from calib.evaluate import ape_rmse, dead_reckon_run
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.plan import (
    Plan,
    PlanNoise,
    baseline_bound,
    ends_only,
    limits_of,
    plan_fixes,
    plan_mocap,
    repeat_runs,
    replan_duration,
    robot_limits,
)
from sim.sensors import simulate_run
from sim.trajectories import exciting, square
from sim.validation import REPORT_NAMES, REPORT_UNITS, shared_truth

NOMINAL = Robot.nominal_omr4()
NOISE = PlanNoise()
DURATION_S = 60.0


def _row(label: str, values: np.ndarray, fmt: str = "{:>11.3f}") -> str:
    return f"{label:<34}" + "".join(fmt.format(v) for v in values)


def _header() -> str:
    return f"{'':<34}" + "".join(f"{n:>11}" for n in REPORT_NAMES)


def mocap_ratios(draws: int, evals: int) -> list[Plan]:
    """Plan against each exciting draw within its own limits; print the bound ratios."""
    print(f"== mocap: planned excitation vs exciting, {DURATION_S:.0f} s, within the draw's "
          "own peak wheel speed and acceleration, extent 1.5 m")
    print(_header() + f"{'geo.mean':>10}{'max':>7}  limits (rad/s, m/s^2)   s")
    plans, all_r = [], []
    for d in range(draws):
        t0 = time.perf_counter()
        ex = exciting(np.random.default_rng(d), DURATION_S)
        lim = replace(limits_of(ex, NOMINAL), max_extent_m=1.5)
        plan = plan_mocap(NOMINAL, DURATION_S, lim, NOISE, np.random.default_rng(d),
                          max_evals=evals, baseline=False)
        base = np.asarray(baseline_bound(NOMINAL, ex, DURATION_S, NOISE)["std"])
        r = plan.std / base
        all_r.append(r)
        plans.append(plan)
        print(_row(f"draw {d}", r) + f"{np.exp(np.mean(np.log(r))):>10.3f}{r.max():>7.3f}"
              f"  {lim.max_wheel_speed_radps:6.2f} {lim.max_accel_mps2:6.3f}"
              f"  {time.perf_counter() - t0:6.0f}", flush=True)
    arr = np.array(all_r)
    per_param = np.exp(np.mean(np.log(arr), axis=0))
    print(_row("geometric mean over draws", per_param)
          + f"{np.exp(np.mean(np.log(arr))):>10.3f}{per_param.max():>7.3f}")
    print(f"target: geometric mean <= 0.75, none above 0.9; worst draw: geometric mean "
          f"{np.max(np.exp(np.mean(np.log(arr), axis=1))):.3f}, largest ratio {arr.max():.3f}")
    return plans


def mocap_empirical(plan: Plan, seeds: int) -> None:
    """RMSE of calibrate on the planned excitation over its predicted std."""
    run = plan.runs[0]
    err, rep = [], []
    for s in range(seeds):
        rng = np.random.default_rng(10_000 + s)
        truth = shared_truth(NOMINAL, rng)
        res = simulate_run(NOMINAL, truth, run.trajectory, run.duration_s, rng,
                           NOISE.sensors("mocap", True), SlipSettings(slip_sigma=NOISE.slip_sigma))
        sol = calibrate([res.log], NOMINAL, NOISE.options("mocap")).solution
        err.append(sol.p[:5] - truth.params("shared"))
        rep.append(np.sqrt(np.diag(sol.covariance))[:5])
    e = np.array(err) * REPORT_UNITS
    rmse = np.sqrt(np.mean(e**2, axis=0))
    pred = plan.std * REPORT_UNITS
    print(f"== mocap: {seeds} seeds of the standard scenario on the plan of draw 0")
    print(_header())
    print(_row("predicted std (bound)", pred, "{:>11.4g}"))
    print(_row("empirical RMSE", rmse, "{:>11.4g}"))
    print(_row("RMSE / predicted (target <= 1.5)", rmse / pred))
    print(_row("reported / empirical spread", np.mean(np.array(rep) * REPORT_UNITS, axis=0)
               / np.std(e, axis=0, ddof=1)), flush=True)


def fixes_study(seeds: int, evals: int, mocap_plan: Plan) -> Plan:
    """The fixes figures: RMSE over the bound, reported over empirical, held-out errors."""
    lim = robot_limits(NOMINAL, max_extent_m=4.0)
    t0 = time.perf_counter()
    plan = plan_fixes(NOMINAL, 8, 60.0, lim, NOISE, np.random.default_rng(0), max_evals=evals)
    print(f"== fixes: {len(plan.runs)} open runs planned in {time.perf_counter() - t0:.0f} s "
          f"(wheel speed <= {lim.max_wheel_speed_radps:.1f} rad/s, accel <= "
          f"{lim.max_accel_mps2:.2f} m/s^2, floor {lim.max_extent_m:g} m), run lengths "
          + ", ".join(f"{r.duration_s:.1f}" for r in plan.runs) + " s; fixes at "
          f"{NOISE.fix_sigma_pos_m * 1e3:g} mm / {NOISE.fix_sigma_yaw_deg:g} deg")
    opts = NOISE.options("fixes")
    mrun = mocap_plan.runs[0]
    err, rep, rep_raw = [], [], []
    dr: dict[str, list[float]] = {"nominal": [], "fixes": [], "mocap": []}
    for s in range(seeds):
        rng = np.random.default_rng(20_000 + s)
        truth = shared_truth(NOMINAL, rng)
        logs = []
        for r in plan.runs:
            res = simulate_run(NOMINAL, truth, r.trajectory, r.duration_s, rng,
                               NOISE.sensors("fixes", True),
                               SlipSettings(slip_sigma=NOISE.slip_sigma), name=r.name)
            logs.append(ends_only(res.log))
        sol = calibrate([as_fixes(lg) for lg in logs], NOMINAL, opts, "graph").solution
        err.append(sol.p[:5] - truth.params("shared"))
        sd = np.sqrt(np.diag(sol.covariance))[:5]
        rep.append(sd)
        rep_raw.append(sd / np.asarray(sol.extra.get("std_inflation", np.ones(5)))[:5])
        fixed = NOMINAL.with_params("shared", sol.p[:5])
        mres = simulate_run(NOMINAL, truth, mrun.trajectory, mrun.duration_s, rng,
                            NOISE.sensors("mocap", True),
                            SlipSettings(slip_sigma=NOISE.slip_sigma))
        mocap_robot = calibrate([mres.log], NOMINAL, NOISE.options("mocap")).calibration.robot
        for held in (square(direction="both"), exciting(rng, DURATION_S)):
            hres = simulate_run(NOMINAL, truth, held, held.duration_s, rng,
                                NOISE.sensors("mocap", False),
                                SlipSettings(slip_sigma=NOISE.slip_sigma))
            for key, robot in (("nominal", NOMINAL), ("fixes", fixed), ("mocap", mocap_robot)):
                _, est, true = dead_reckon_run(hres.log, robot)
                dr[key].append(ape_rmse(est, true))
    e = np.array(err) * REPORT_UNITS
    rmse = np.sqrt(np.mean(e**2, axis=0))
    bound = plan.std * REPORT_UNITS
    spread = np.std(e, axis=0, ddof=1)
    print(_header())
    print(_row("bound (std)", bound, "{:>11.4g}"))
    print(_row("empirical RMSE", rmse, "{:>11.4g}"))
    print(_row("RMSE / bound (target <= 1.5)", rmse / bound))
    print(_row("reported / empirical (+-30 %)", np.mean(np.array(rep) * REPORT_UNITS, axis=0)
               / spread))
    print(_row("  same, before run-to-run inflation",
               np.mean(np.array(rep_raw) * REPORT_UNITS, axis=0) / spread))
    nominal = float(np.mean(dr["nominal"]))
    print(f"held-out dead reckoning ({seeds} robots x 2 runs), APE RMSE: nominal "
          f"{nominal * 1e3:.2f} mm, fixes calibration {np.mean(dr['fixes']) * 1e3:.2f} mm "
          f"({np.mean(dr['fixes']) / nominal:.3f} x nominal, target <= 0.1), mocap "
          f"calibration {np.mean(dr['mocap']) * 1e3:.2f} mm "
          f"({np.mean(dr['mocap']) / nominal:.3f} x nominal)", flush=True)
    return plan


def scaling(mocap_plan: Plan, fixes_plan: Plan) -> None:
    """Variance at twice the motion over the variance at once (1/duration predicts 0.5)."""
    twice = replan_duration(mocap_plan, 2 * mocap_plan.duration_s)
    rep = repeat_runs(fixes_plan, 2)
    print("== bound scaling behind --target-std: variance at twice the motion / at once")
    print(_header())
    print(_row("mocap, 120 s / 60 s", np.diag(twice.covariance) / np.diag(mocap_plan.covariance)))
    print(_row("fixes, 16 runs / 8 runs", np.diag(rep.covariance) / np.diag(fixes_plan.covariance)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--draws", type=int, default=5)
    ap.add_argument("--evals", type=int, default=300)
    ap.add_argument("--quick", action="store_true", help="3 draws, 60 evals, 8 seeds")
    a = ap.parse_args()
    if a.quick:
        a.draws, a.evals, a.seeds = 3, 60, 8
    t0 = time.perf_counter()
    plans = mocap_ratios(a.draws, a.evals)
    mocap_empirical(plans[0], a.seeds)
    fixes = fixes_study(a.seeds, a.evals, plans[0])
    scaling(plans[0], fixes)
    print(f"total {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
