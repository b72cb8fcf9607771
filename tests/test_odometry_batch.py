"""The batched numpy path agrees with the filterpy path (the streaming node) to 1e-9 on the same
inputs: gyro with bias, consider parameters, slip bursts the gate acts on, runs of different
lengths, a gap, an unaligned gyro with a dropout, and per-run robots."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import InputError
from calib.odometry.batch import filter_batch, run_batch
from calib.odometry.ekf import GyroNoise, OdometryConfig
from calib.odometry.node import run_odometry
from calib.odometry.runs import prepare_intervals
from calib.robot import Calibration, Robot
from sim import GyroSettings, SensorSettings, SlipSettings, draw_truth, exciting, simulate_run

NOMINAL = Robot.nominal_omr4()
TOL = 1e-9


@pytest.fixture(scope="module")
def logs():
    rng = np.random.default_rng(41)
    truth = draw_truth(NOMINAL, rng).robot
    slip = SlipSettings(slip_sigma=0.01, burst_rate_hz=2.0, burst_slip_sigma=0.1)
    out = []
    for k, (dur, hz) in enumerate(((4.0, 200.0), (3.0, 130.0), (3.5, 200.0))):
        res = simulate_run(NOMINAL, truth, exciting(rng, dur), dur, rng,
                           SensorSettings(gyro=GyroSettings(rate_hz=hz, bias_radps=0.01)), slip)
        log = res.log
        if k == 1:  # unaligned gyro stamps with a dropout, and an encoder gap
            keep = np.ones(log.gyro_t.size, dtype=bool)
            keep[100:140] = False
            enc = np.ones(log.enc_t.size, dtype=bool)
            enc[150:180] = False
            log = dataclasses.replace(log, gyro_t=log.gyro_t[keep] + 0.0017,
                                      gyro_z=log.gyro_z[keep], enc_t=log.enc_t[enc],
                                      ticks=log.ticks[enc])
        out.append(log)
    return truth, out


def _calibration(truth: Robot) -> Calibration:
    names = ("skew_1", "skew_2", "skew_3", "radius", "arm")
    std = np.array([0.05, 0.05, 0.05, 2e-5, 5e-5])
    return Calibration(truth.with_params("shared", truth.params("shared")), "shared", None,
                       names, np.diag(std**2))


def _assert_same(a, b):
    for name in ("t", "pose", "twist", "pose_cov", "twist_cov"):
        x, y = getattr(a.track, name), getattr(b.track, name)
        assert x.shape == y.shape
        scale = 1.0 if name in ("t", "pose", "twist") else max(1e-12, float(np.abs(x).max()))
        assert np.max(np.abs(x - y)) <= TOL * scale, name
    sa, sb = a.summary, b.summary
    for field in ("messages", "encoder", "gyro", "dropped", "gyro_unused", "gaps",
                  "gated_samples"):
        assert getattr(sa, field) == getattr(sb, field), field
    assert [(e.wheel, e.samples) for e in sa.slip_events] == \
        [(e.wheel, e.samples) for e in sb.slip_events]
    assert sa.distance_m == pytest.approx(sb.distance_m, abs=1e-9)


def test_batched_path_agrees_with_filterpy_with_gyro_consider_and_gating(logs):
    truth, runs = logs
    cfg = OdometryConfig.from_calibration(_calibration(truth), gyro=GyroNoise())
    assert cfg.gating and cfg.param_cov is not None
    batched = run_batch(runs, cfg)
    single = [run_odometry(log, cfg) for log in runs]
    for a, b in zip(single, batched, strict=True):
        _assert_same(a, b)
    assert sum(r.summary.gated_samples for r in single) > 10  # the gate did act
    assert single[1].summary.gaps == 1
    assert len({len(r.track) for r in single}) == 3


def test_batched_path_agrees_with_per_run_robots_and_encoders_only(logs):
    truth, runs = logs
    robots = [truth, NOMINAL, truth.with_params("shared", [0.03, 0.0, -0.02, 0.0405, 0.198])]
    cfgs = [OdometryConfig.for_robot(r) for r in robots]
    batched = run_batch(runs, cfgs)
    for log, cfg, b in zip(runs, cfgs, batched, strict=True):
        _assert_same(run_odometry(log, cfg), b)


def test_batched_runs_must_share_their_settings(logs):
    truth, runs = logs
    ivs = [prepare_intervals(log, OdometryConfig.for_robot(truth)) for log in runs[:2]]
    mixed = [OdometryConfig.for_robot(truth), OdometryConfig.for_robot(truth, slip_sigma=0.02)]
    with pytest.raises(InputError, match="share"):
        filter_batch(ivs, mixed)
    with pytest.raises(InputError, match="configurations"):
        filter_batch(ivs, mixed[:1])
    with pytest.raises(InputError, match="at least one"):
        filter_batch([], mixed[0])
    with pytest.raises(InputError, match="start_poses"):
        filter_batch(ivs, mixed[0], start_poses=np.zeros((3, 3)))
