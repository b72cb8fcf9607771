"""The noise model on the real robot: the reference split's held-out runs and the two halves.

Prints, against the figures of the slip-only noise model (issue 16's "today" column):

* the no-flag calibration of the reference split's calibration sessions (its noise levels);
* ``omnical odom``'s filter on the 12 test runs with that calibration: the mean NEES of the
  position and heading (3 dof) at 25, 50, 75 and 100 % of each run (3 is honest; the 95 %
  interval of a mean of 12 chi-square(3) values is [1.8, 4.5]) and the mean final error;
* the calibrated dead reckoning's mean final error on the test runs;
* the two halves of the calibration sessions (odd and even runs of each) calibrated apart:
  the z-score of their difference for every parameter (|z| <= 2.5 is honest).

Usage: ``python benchmarks/bench_real_noise.py [--shared DIR]``. Skips (exit 0 with a note)
without the shared OptiOdom sample.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from calib import se2
from calib.estimate import EstimationOptions, calibrate
from calib.evaluate import dead_reckon_run, summarise, track_errors
from calib.io import read_logs, read_optiodom_robot
from calib.odometry import OdometryConfig, choose_noise, run_odometry

ROOT = Path(__file__).resolve().parents[1]
TRAIN = ("square/221220201934", "circular/221220201701")
TEST = ("joystick/221220202228", "circular/221220201643", "circular/221220201716")
FRACTIONS = (0.25, 0.5, 0.75, 1.0)
#: The slip-only model's figures (issue 16, measured on the same split).
BEFORE = {"nees": (1.74, 0.81, 0.79, 0.71), "ekf_final_m": 0.0716, "dr_final_m": 0.0583}


def _calibrate(logs: list, robot: object, model: str = "auto") -> object:
    """What ``omnical calibrate`` does without flags on mocap: auto model and back end, the
    marker offset fitted (with the shared model)."""
    return calibrate(logs, robot, EstimationOptions(model=model, marker_offset=True),  # type: ignore[arg-type]
                     "auto")


def _marker_pose(x: np.ndarray, cov: np.ndarray, m: tuple[float, float, float]
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The marker's pose ``X M`` and its covariance from the base pose ``X`` (3,), (3, 3)."""
    mx, my, myaw = m
    c, s = np.cos(x[2]), np.sin(x[2])
    z = np.array([x[0] + c * mx - s * my, x[1] + s * mx + c * my, x[2] + myaw])
    j = np.array([[1.0, 0.0, -s * mx - c * my], [0.0, 1.0, c * mx - s * my], [0.0, 0.0, 1.0]])
    return z, j @ cov @ j.T


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shared", default=str(ROOT.parent / "shared"))
    args = ap.parse_args(argv)
    data = Path(args.shared) / "datasets" / "optiodom-omni3"
    if not data.is_dir():
        print(f"bench_real_noise: no OptiOdom sample at {data}; skipped")
        return 0
    robot = read_optiodom_robot(data / TRAIN[0])
    train = read_logs([data / s for s in TRAIN], robot)
    t0 = time.process_time()
    res = _calibrate(train, robot)
    cal = res.calibration  # type: ignore[attr-defined]
    print(f"calibration of {len(train)} runs: {time.process_time() - t0:.1f} s CPU, estimator "
          f"{cal.fit.get('estimator_selection', {}).get('chosen')}, noise {cal.noise.to_dict()}")
    noise = choose_noise(cal, None, "split")
    config = OdometryConfig.from_calibration(cal, consider=True, slip_sigma=noise.slip_sigma,
                                             wheel_walk=noise.wheel_walk)
    test = read_logs([data / s for s in TEST], cal.robot)
    ext = cal.mocap_extrinsic
    m = (ext.x_m, ext.y_m, float(np.radians(ext.yaw_deg)))
    nees = np.zeros((len(test), len(FRACTIONS)))
    final, dr = [], []
    for i, run in enumerate(test):
        t, est, truth = dead_reckon_run(run, cal.robot, ext)
        dr.append(track_errors(run.name, t, est, truth))
        # the filter's base starts at Z_0 M^-1 and its marker X M is compared with Z
        start = se2.compose(truth[0], se2.inverse(np.array(m)))
        track = run_odometry(run, config, start_pose=start).track
        for j, f in enumerate(FRACTIONS):
            kt = min(round(f * (t.size - 1)), t.size - 1)
            k = min(int(np.searchsorted(track.t, t[kt] - 1e-9)), track.t.size - 1)
            z, cov = _marker_pose(track.pose[k], track.pose_cov[k], m)
            e = truth[kt] - z
            e[2] = se2.wrap_angle(e[2])
            nees[i, j] = float(e @ np.linalg.solve(cov, e))
            if f == 1.0:
                final.append(float(np.hypot(e[0], e[1])))
    mean_nees = nees.mean(axis=0)
    print("EKF mean NEES at 25/50/75/100 %: "
          + " / ".join(f"{v:.2f}" for v in mean_nees) + "  (before "
          + " / ".join(f"{v:.2f}" for v in BEFORE["nees"]) + "; honest 1.8-4.5)")
    print(f"EKF mean final error {np.mean(final):.4f} m (before {BEFORE['ekf_final_m']:.4f}); "
          f"calibrated DR {summarise(dr)['mean_final_position_m']:.4f} m "
          f"(before {BEFORE['dr_final_m']:.4f})")
    halves = [[r for k, r in enumerate(train) if k % 2 == h] for h in (0, 1)]
    fits = [_calibrate(h, robot) for h in halves]
    if fits[0].layout.names != fits[1].layout.names:  # type: ignore[attr-defined]
        print("halves chose different models; both refitted shared")
        fits = [_calibrate(h, robot, "shared") for h in halves]
    sols = [f.solution for f in fits]  # type: ignore[attr-defined]
    names = fits[0].layout.names  # type: ignore[attr-defined]
    n = len(names)
    d = sols[0].p[:n] - sols[1].p[:n]
    sd = np.sqrt(np.diag(sols[0].covariance)[:n] + np.diag(sols[1].covariance)[:n])
    z = d / sd
    print("halves (even / odd runs) z: " + ", ".join(f"{nm} {v:+.2f}" for nm, v in
                                                      zip(names, z, strict=True))
          + f"; max |z| {np.max(np.abs(z)):.2f} (honest <= 2.5)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
