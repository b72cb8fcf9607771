"""The GTSAM pitfall, measured: CustomFactor + LevenbergMarquardtOptimizer vs our design.

The same problem (Pose2 per mocap stamp, one calibration vector, odometry factors, mocap priors,
plain least squares) is solved twice: (a) the textbook way, a ``NonlinearFactorGraph`` of
``gtsam.CustomFactor`` odometry factors whose error functions call the shared residual code
window by window, optimised by ``gtsam.LevenbergMarquardtOptimizer``; (b) ``solve_graph``,
which linearises all factors at once in numpy and lets GTSAM eliminate. Prints times and the
difference of the two estimates.

    python benchmarks/bench_gtsam_customfactor.py [--seconds 40]
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import gtsam
import numpy as np

from calib.estimate import EstimationOptions, SolverParams
from calib.estimate.api import initial_guess
from calib.estimate.graph import CAL, pose_key, solve_graph
from calib.estimate.problem import prepare_runs
from calib.estimate.residuals import (
    base_poses,
    body_increments,
    odometry_terms,
    right_chart,
    window_prediction,
)
from calib.robot import Robot
from calib.se2 import between, between_jacobian, wrap_angle
from sim.kinematic import SlipSettings
from sim.sensors import SensorSettings, simulate_run
from sim.trajectories import exciting

NOMINAL = Robot.nominal_omr4()


def _odometry_error(layout, beta, phi, this, values, jacobians):
    """One odometry window as a CustomFactor error (the shared residual code)."""
    xa, xb = values.atPose2(this.keys()[0]), values.atPose2(this.keys()[1])
    p = values.atVector(CAL)
    a = np.array([[xa.x(), xa.y(), xa.theta()]])
    b = np.array([[xb.x(), xb.y(), xb.theta()]])
    xi, dxi_m, _ = body_increments(layout.model, p, beta, phi)
    d, dd, _ = window_prediction(xi, dxi_m, np.zeros(phi.shape[0], dtype=np.int64), 1)
    e = between(a, b)[0] - d[0]
    e[2] = wrap_angle(e[2])
    if jacobians is not None:
        ja, jb = between_jacobian(a, b)
        jacobians[0] = ja[0] @ right_chart(a)[0]
        jacobians[1] = jb[0] @ right_chart(b)[0]
        jacobians[2] = -dd[0]
    return e


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=40.0, help="run length (100 poses/s)")
    a = ap.parse_args()
    rng = np.random.default_rng(5)
    res = simulate_run(NOMINAL, NOMINAL, exciting(rng, duration_s=a.seconds), a.seconds, rng,
                       SensorSettings(), SlipSettings(slip_sigma=0.01))
    opts = EstimationOptions(robust_k=np.inf, loss="huber",
                             solver=SolverParams(max_iterations=20))
    runs, layout = prepare_runs([res.log], NOMINAL, opts)
    run = runs[0]
    p0 = initial_guess(runs, layout, NOMINAL)
    poses, _ = base_poses(run, layout, p0)
    terms = odometry_terms(run, 0, layout, p0, poses, NOMINAL.beta, opts.noise)
    grid = run.grid(0.0)

    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    values.insert(CAL, p0)
    prior = gtsam.noiseModel.Diagonal.Sigmas(opts.noise.mocap_sigmas())
    for i, (x, z) in enumerate(zip(poses, run.gt_pose, strict=True)):
        values.insert(pose_key(i), gtsam.Pose2(*x))
        graph.add(gtsam.PriorFactorPose2(pose_key(i), gtsam.Pose2(*z), prior))
    for w in range(terms.e.shape[0]):
        phi = grid.phi[grid.win == w]
        graph.add(gtsam.CustomFactor(
            gtsam.noiseModel.Gaussian.Covariance(terms.cov[w]),
            [pose_key(w), pose_key(w + 1), CAL],
            partial(_odometry_error, layout, NOMINAL.beta, phi)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(20)
    t0 = time.perf_counter()
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    t_lm = time.perf_counter() - t0
    p_lm = result.atVector(CAL)

    t0 = time.perf_counter()
    sol = solve_graph(runs, layout, p0, NOMINAL.beta, opts)
    t_ours = time.perf_counter() - t0
    sd = np.sqrt(np.diag(sol.covariance))
    print(f"{run.gt_t.size} poses, {graph.size()} factors")
    print(f"  CustomFactor + LevenbergMarquardtOptimizer: {t_lm:7.2f} s")
    print(f"  solve_graph (vectorised linearisation):     {t_ours:7.2f} s   "
          f"ratio {t_lm / t_ours:.1f}x")
    print(f"  estimates differ by {np.max(np.abs(p_lm - sol.p) / sd):.3f} standard deviations")


if __name__ == "__main__":
    main()
