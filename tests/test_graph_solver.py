"""The graph back end's banded solver against GTSAM's elimination, its reference.

The banded solver (:data:`calib.estimate.graph_system.LINEAR_SOLVER` ``"banded"``: the normal
equations in bulk, each run's pose chain a banded Cholesky, the Schur complement onto the
calibration) must give GTSAM's solution of the same linear system: the damped step, the
undamped step, the calibration's marginal covariance and the per-run information and scores,
to 1e-9 relative. The reference graph here has no calibration proxies (one segment): with the
proxies' hard ties GTSAM's own solution of a multi-run system is only good to about 1e-5
relative (against a sparse LU of the same normal equations, which the banded solver matches to
1e-10). Between pose fixes with knots (no priors) GTSAM's elimination itself is good to 4e-9
in the step and 2e-7 in the covariance, the banded solver to 1e-13 against a dense QR of the
whitened Jacobian: there the dense QR is the reference to 1e-9 and GTSAM is held to 1e-6.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from calib.estimate import EstimationOptions, graph, graph_system
from calib.estimate.api import initial_guess
from calib.estimate.problem import as_fixes, prepare_runs
from calib.estimate.residuals import base_poses, prior_weights
from calib.io.optiodom import read_optiodom, read_optiodom_robot
from calib.robot import Robot
from sim.kinematic import SlipSettings
from sim.plan import PlanNoise, ends_only, open_line_runs
from sim.sensors import GyroSettings, SensorSettings, simulate_run
from sim.trajectories import rotation
from sim.validation import shared_truth, standard_scenario

RTOL = 1e-9


def _system(runs, layout, p, beta, options):
    poses = [base_poses(r, layout, p)[0] for r in runs]
    offsets = [int(o) for o in np.cumsum([0] + [r.n_poses for r in runs])[:-1]]
    lin = graph_system.linearize(runs, layout, p, poses, beta, options.noise, options.robust_k,
                           np.ones(len(runs)), offsets, "cauchy")
    return lin, sum(r.n_poses for r in runs)


def _both(monkeypatch, fn):
    """``fn()`` with the GTSAM reference (no proxies) and with the banded solver."""
    monkeypatch.setattr(graph_system, "SEGMENT", 10**9)
    monkeypatch.setattr(graph_system, "LINEAR_SOLVER", "gtsam")
    ref = fn()
    monkeypatch.setattr(graph_system, "LINEAR_SOLVER", "banded")
    return ref, fn()


def _close(new, ref, rtol=RTOL):
    new, ref = np.asarray(new), np.asarray(ref)
    assert np.max(np.abs(new - ref)) <= rtol * np.max(np.abs(ref)), \
        np.max(np.abs(new - ref)) / np.max(np.abs(ref))


def _check(monkeypatch, lin, n_poses, runs, rtol=RTOL):
    for damping in (1e-3, 1e-7, 0.0):
        ref, new = _both(monkeypatch, lambda d=damping: graph_system.damped_step(
            replace(lin, normal=None), n_poses, d))
        _close(new[0], ref[0], rtol)
        _close(new[1], ref[1], rtol)
    ref, new = _both(monkeypatch,
                     lambda: graph_system.covariance(replace(lin, normal=None), n_poses))
    _close(new, ref, rtol)
    ref, new = _both(monkeypatch,
                     lambda: graph_system.run_scores_at(replace(lin, normal=None), runs))
    _close(new[0], ref[0], rtol)
    _close(new[1], ref[1], rtol)


def _dense_step(lin, n_poses, damping):
    """The damped step by a dense QR (``lstsq``) of the whitened Jacobian, damping rows below."""
    w_count, rows = lin.oa.shape[:2]
    size = lin.oc.shape[2]
    jac = np.zeros((w_count * rows + 3 * n_poses, 3 * n_poses + size))
    rhs = np.zeros(jac.shape[0])
    for w in range(w_count):
        sl = slice(w * rows, (w + 1) * rows)
        a, b = 3 * lin.o_ka[w], 3 * lin.o_kb[w]
        jac[sl, a:a + 3], jac[sl, b:b + 3], jac[sl, 3 * n_poses:] = lin.oa[w], lin.ob[w], \
            lin.oc[w]
        rhs[sl] = lin.orhs[w]
    for i in range(n_poses):
        sl = slice(w_count * rows + 3 * i, w_count * rows + 3 * i + 3)
        jac[sl, 3 * i:3 * i + 3], jac[sl, 3 * n_poses:], rhs[sl] = lin.ma[i], lin.mc[i], \
            lin.mrhs[i]
    floor = np.r_[np.full(3 * n_poses, 1e-9), np.full(size, 1e-12)]
    damp = np.diag(np.sqrt(damping * np.maximum(np.sum(jac**2, axis=0), floor)))
    x = np.linalg.lstsq(np.vstack([jac, damp]), np.r_[rhs, np.zeros(jac.shape[1])],
                        rcond=None)[0]
    r_inv = np.linalg.inv(np.linalg.qr(jac, mode="r"))
    cov = (r_inv @ r_inv.T)[3 * n_poses:, 3 * n_poses:]
    return x[3 * n_poses:], x[:3 * n_poses].reshape(-1, 3), cov


def test_banded_solver_is_gtsams_on_a_real_session(monkeypatch, optiodom_dir):
    """Two runs of an OptiOdom session (2.6k poses), shared model with the marker offset."""
    session = optiodom_dir / "square" / "221220201934"
    robot = read_optiodom_robot(session)
    options = EstimationOptions(model="shared", marker_offset=True)
    runs, layout = prepare_runs(read_optiodom(session)[:2], robot, options)
    p = initial_guess(runs, layout, robot)
    lin, n_poses = _system(runs, layout, p, robot.beta, options)
    assert graph_system._chain_factors(lin)
    _check(monkeypatch, lin, n_poses, runs)


def test_banded_solver_is_gtsams_on_a_synthetic_log(monkeypatch):
    """The standard scenario (30 s), per-wheel model with one clock offset, away from the
    optimum (the linear start, skews off by a degree)."""
    nominal, _, res = standard_scenario(5, 30.0)
    options = EstimationOptions(model="per-wheel", clock_offset=True)
    runs, layout = prepare_runs([res.log], nominal, options)
    p = initial_guess(runs, layout, nominal)
    p[:3] += np.radians(1.0)
    lin, n_poses = _system(runs, layout, p, nominal.beta, options)
    _check(monkeypatch, lin, n_poses, runs)


def test_banded_solver_is_gtsams_with_stamp_jitter(monkeypatch):
    """Stamp jitter in the noise: each mocap prior's covariance is a full 3x3 (the jitter's
    term couples the pose's components where the robot moves), so are its whitening and the
    prior's block rows; a short synthetic log (10 s), shared model with the marker offset and
    a clock offset, away from the optimum."""
    nominal, _, res = standard_scenario(3, 10.0)
    noise = replace(EstimationOptions().noise, stamp_jitter_s=3e-3)
    options = EstimationOptions(model="shared", marker_offset=True, clock_offset=True,
                                noise=noise)
    runs, layout = prepare_runs([res.log], nominal, options)
    p = initial_guess(runs, layout, nominal)
    p[:3] += np.radians(1.0)
    wm = prior_weights(runs[0], noise)
    off = wm - np.einsum("mab,ab->mab", wm, np.eye(3))
    # The whitening is dense (not diagonal), and not a small correction of a diagonal one.
    assert np.max(np.abs(off)) > 0.1 * np.max(np.abs(np.diagonal(wm, axis1=1, axis2=2)))
    lin, n_poses = _system(runs, layout, p, nominal.beta, options)
    assert graph_system._chain_factors(lin)
    _check(monkeypatch, lin, n_poses, runs)


def test_banded_solver_is_gtsams_with_a_gyro_and_knots(monkeypatch):
    """Open runs between pose fixes with a gyro: knots without priors, four-row odometry
    factors, a gyro bias per run."""
    nominal = Robot.nominal_omr4()
    noise = PlanNoise()
    rng = np.random.default_rng(7)
    truth = shared_truth(nominal, rng)
    sensors = replace(noise.sensors("fixes", True), gyro=GyroSettings(bias_radps=0.005))
    logs = [as_fixes(ends_only(simulate_run(nominal, truth, r.trajectory, r.duration_s, rng,
                                            sensors, SlipSettings(slip_sigma=0.01),
                                            name=r.name).log))
            for r in open_line_runs(nominal)[:3]]
    options = EstimationOptions(gyro=True, estimate_noise=False)
    runs, layout = prepare_runs(logs, nominal, options)
    assert layout.has_gyro and any(r.knot_t.size for r in runs)
    p = initial_guess(runs, layout, nominal)
    lin, n_poses = _system(runs, layout, p, nominal.beta, options)
    assert lin.odo.shape[1] == 4
    for damping in (1e-3, 1e-7, 0.0):
        ref = _dense_step(lin, n_poses, damping)
        new = graph_system.damped_step(replace(lin, normal=None), n_poses, damping)
        _close(new[0], ref[0])
        _close(new[1], ref[1])
    _close(graph_system.covariance(replace(lin, normal=None), n_poses),
           ref[2] * np.outer(lin.cal_scale, lin.cal_scale))
    _check(monkeypatch, lin, n_poses, runs, rtol=1e-6)


def test_a_singular_system_raises_as_gtsam_does(monkeypatch):
    """A pure rotation cannot tell r from L: at the truth both solvers call the system
    indeterminant (RuntimeError, GTSAM's message naming the calibration variable)."""
    nominal = Robot.nominal_omr4()
    rng = np.random.default_rng(1)
    truth = shared_truth(nominal, rng)
    res = simulate_run(nominal, truth, rotation(), 10.0, rng, SensorSettings(),
                       SlipSettings(slip_sigma=0.0))
    options = EstimationOptions()
    runs, layout = prepare_runs([res.log], truth, options)
    p = np.zeros(layout.size)
    p[: layout.n_model] = truth.params(layout.model)
    for solver in ("gtsam", "banded"):
        monkeypatch.setattr(graph_system, "LINEAR_SOLVER", solver)
        with pytest.raises(RuntimeError, match="Indeterminate linear system detected"):
            graph.marginal_covariance(runs, layout, p, truth.beta, options)
