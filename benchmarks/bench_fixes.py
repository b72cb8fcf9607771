"""Pose fixes through ``calibrate``: the issue-10 figures for start and end poses only.

``--robots`` (120) simulated robots of the shared model (skews +-3 deg, radius and arm +-2 %),
each driven on 8 open runs (directions over a half turn on a 4 m floor, every other one
turning, as ``omnical plan --reference fixes`` lays them out) and calibrated by ``calibrate``
(graph, shared) from the start and end poses alone, measured at 2 mm / 0.5 deg. Per parameter:
the RMSE against the root-mean-square Cramer-Rao bound of the same fixes (target <= 1.5), the
reported std against the empirical spread (target within 30 %), the coverage of the reported
95 % intervals and the share of robots whose std the run-to-run check inflated. Then the same
robots calibrated with their 200 Hz gyro as well (``--gyro``: 0.002 rad/s per sample, a bias of
0.005 rad/s per run, estimated with the gyro's scale error): the same figures against the bound
with the gyro, and the ratio of the reported std with the gyro to that without. Two worker
processes.

    python benchmarks/bench_fixes.py [--robots 120] [--seed 30000] [--fix-mm 2 --fix-deg 0.5]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from multiprocessing import Pool

import numpy as np

from calib.estimate import EstimationOptions, NoiseModel, calibrate, cramer_rao_bound
from calib.estimate.problem import as_fixes
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.plan import PlanNoise, ends_only, open_line_runs
from sim.sensors import GyroSettings, simulate_run
from sim.validation import shared_truth

NOMINAL = Robot.nominal_omr4()


def scenario(fix_mm: float = 2.0, fix_deg: float = 0.5
             ) -> tuple[PlanNoise, EstimationOptions, EstimationOptions]:
    """Simulator noise (fixes at ``fix_mm`` / ``fix_deg``, 1 % slip), options without and with
    the gyro."""
    noise = PlanNoise(fix_sigma_pos_m=fix_mm * 1e-3, fix_sigma_yaw_deg=fix_deg)
    options = EstimationOptions(noise=NoiseModel(noise.fix_sigma_pos_m, noise.fix_sigma_yaw_deg,
                                                 noise.slip_sigma), estimate_noise=False)
    return noise, options, replace(options, gyro=True)


GYRO = GyroSettings(bias_radps=0.005)  # the sensor streams are independent: the encoders and
# fixes are those of a run without the gyro
NAMES = ("skew_1", "skew_2", "skew_3", "radius", "arm")

Row = tuple[bool, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def one_robot(job: tuple[int, float, float]) -> tuple[Row, Row]:
    """Per mode (fixes, fixes + gyro): reliable flag, error, reported std, bound std and
    inflation of one robot (seed, fix noise in mm and deg), each shape (5,)."""
    seed, fix_mm, fix_deg = job
    noise, plain, gyro = scenario(fix_mm, fix_deg)
    rng = np.random.default_rng(seed)
    truth = shared_truth(NOMINAL, rng)
    logs, ends = [], []
    sensors = replace(noise.sensors("fixes", True), gyro=GYRO)
    for r in open_line_runs(NOMINAL):
        res = simulate_run(NOMINAL, truth, r.trajectory, r.duration_s, rng, sensors,
                           SlipSettings(slip_sigma=noise.slip_sigma), name=r.name)
        logs.append(as_fixes(ends_only(res.log)))
        ends.append(res.truth_pose[[0, -1]])
    rows = []
    for options in (plain, gyro):
        result = calibrate(logs, NOMINAL, options, "graph")
        bound, _ = cramer_rao_bound(logs, truth, options, ends)
        err = result.solution.p[:5] - truth.params("shared")
        std = np.sqrt(np.diag(result.solution.covariance))[:5]
        inflation = np.asarray(result.solution.extra.get("std_inflation", np.ones(5)))[:5]
        rows.append((result.reliable, err, std, np.sqrt(np.diag(bound))[:5], inflation))
    return rows[0], rows[1]


def table(rows: list[Row], title: str) -> tuple[bool, np.ndarray]:
    """Print one mode's figures; whether its targets are met, and its RMS reported std."""
    ok = np.array([r[0] for r in rows])
    err, std, bound, infl = (np.array([r[k] for r in rows]) for k in (1, 2, 3, 4))
    rmse = np.sqrt(np.mean(err**2, axis=0))
    rms_bound = np.sqrt(np.mean(bound**2, axis=0))
    rms_std = np.sqrt(np.mean(std**2, axis=0))
    cover = np.mean(np.abs(err / std) < 1.96, axis=0)
    print(f"{title}: {ok.sum()} of {ok.size} reliable")
    print(f"  {'parameter':10s} {'RMSE/bound':>10s} {'reported/empirical':>18s} "
          f"{'coverage':>9s} {'inflated':>9s}")
    for k, name in enumerate(NAMES):
        print(f"  {name:10s} {rmse[k] / rms_bound[k]:10.3f} {rms_std[k] / rmse[k]:18.3f} "
              f"{cover[k]:8.1%} {np.mean(infl[:, k] > 1.0):8.1%}")
    good = bool(np.all(rmse / rms_bound <= 1.5) and np.all(np.abs(rms_std / rmse - 1) <= 0.3)
                and ok.all())
    return good, rms_std


def main() -> int:
    """Run the batch and print the table; exit 1 when a target is missed."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=120)
    ap.add_argument("--seed", type=int, default=30000)
    ap.add_argument("--fix-mm", type=float, default=2.0, help="fix position std, mm (2)")
    ap.add_argument("--fix-deg", type=float, default=0.5, help="fix heading std, deg (0.5)")
    args, _ = ap.parse_known_args()
    t0 = time.perf_counter()
    jobs = [(s, args.fix_mm, args.fix_deg) for s in range(args.seed, args.seed + args.robots)]
    with Pool(2) as pool:
        pairs = pool.map(one_robot, jobs)
    wall = time.perf_counter() - t0
    print(f"pose fixes: {args.robots} robots x 8 open runs, start/end at {args.fix_mm:g} mm / "
          f"{args.fix_deg:g} deg; {wall:.1f} s wall on 2 workers")
    good, std_plain = table([p[0] for p in pairs], "fixes")
    good_gyro, std_gyro = table([p[1] for p in pairs], "fixes + gyro (200 Hz, 0.002 rad/s, "
                                "bias 0.005 rad/s per run)")
    print("  reported std with the gyro / without: " + ", ".join(
        f"{n} {r:.3f}" for n, r in zip(NAMES, std_gyro / std_plain, strict=True)))
    print("targets (RMSE within 1.5x of the bound, std within 30 % of the spread):",
          "met" if good else "MISSED", "(fixes),", "met" if good_gyro else "MISSED",
          "(fixes + gyro)")
    return 0 if good and good_gyro else 1


if __name__ == "__main__":
    sys.exit(main())
