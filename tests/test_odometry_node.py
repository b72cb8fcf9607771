"""The streaming node: gaps predict only, duplicate and out-of-order stamps are dropped and
counted, a wrapping counter is unwrapped, the gyro closes an encoder interval, and a log replay
is the same as pushing its messages one by one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from calib.errors import InputError, WheelMismatchError
from calib.odometry.ekf import GyroNoise, OdometryConfig
from calib.odometry.node import EncoderSample, GyroSample, OdometryNode, run_odometry
from calib.robot import Robot
from calib.runlog import RunLog
from sim import GyroSettings, SensorSettings, SlipSettings, draw_truth, exciting, simulate_run

NOMINAL = Robot.nominal_omr4()


@pytest.fixture(scope="module")
def sim_run():
    rng = np.random.default_rng(31)
    truth = draw_truth(NOMINAL, rng).robot
    res = simulate_run(NOMINAL, truth, exciting(rng, 8.0), 8.0, rng,
                       SensorSettings(gyro=GyroSettings()), SlipSettings(slip_sigma=0.01))
    return truth, res


def _encoders(node: OdometryNode, log: RunLog, rows=None):
    out = []
    for i in range(log.enc_t.size) if rows is None else rows:
        o = node.encoder(log.enc_t[i], log.ticks[i].astype(np.int64))
        if o is not None:
            out.append(o)
    return out


def test_duplicate_and_out_of_order_encoder_samples_are_dropped_and_counted(sim_run):
    truth, res = sim_run
    log = res.log
    cfg = OdometryConfig.for_robot(truth)
    ref = OdometryNode(cfg)
    node = OdometryNode(cfg)
    _encoders(ref, log, range(200))
    _encoders(node, log, range(150))
    x_before = node.filter.x.copy()
    assert node.encoder(log.enc_t[149], log.ticks[149].astype(np.int64)) is None  # duplicate
    assert node.encoder(log.enc_t[100], log.ticks[100].astype(np.int64)) is None  # old
    np.testing.assert_array_equal(node.filter.x, x_before)
    _encoders(node, log, range(150, 200))
    np.testing.assert_array_equal(node.latest.pose, ref.latest.pose)
    s = node.summary
    assert (s.dropped_duplicate, s.dropped_out_of_order, s.dropped) == (1, 1, 2)
    assert s.encoder == 202 and s.messages == 202


def test_gyro_duplicates_out_of_order_and_late_samples_are_dropped(sim_run):
    truth, res = sim_run
    log = res.log
    node = OdometryNode(OdometryConfig.for_robot(truth, gyro=GyroNoise()))
    assert node.gyro(-0.01, 0.0) is None  # before the first encoder sample: unused
    node.encoder(log.enc_t[0], log.ticks[0].astype(np.int64))
    assert node.encoder(log.enc_t[1], log.ticks[1].astype(np.int64)) is None  # waits for gyro
    assert node.pending == log.enc_t[1]
    assert node.gyro(0.005, 0.1) is None
    assert node.gyro(0.005, 0.1) is None  # duplicate
    assert node.gyro(0.004, 0.1) is None  # out of order
    out = node.gyro(0.010, 0.1)  # at the encoder stamp: closes the interval
    assert out is not None and out.t == log.enc_t[1] and node.pending is None
    node.encoder(log.enc_t[2], log.ticks[2].astype(np.int64))
    node.gyro(0.0125, 0.1)
    node.encoder(log.enc_t[3], log.ticks[3].astype(np.int64))  # fuses 2 without a closing one
    assert node.latest.t == log.enc_t[2]
    assert node.gyro(0.0099, 0.1) is None  # older than the last accepted
    assert node.flush().t == log.enc_t[3]
    assert node.gyro(0.029, 0.1) is None  # late: its interval is fused
    s = node.summary
    assert (s.dropped_duplicate, s.dropped_out_of_order, s.dropped_late_gyro) == (1, 2, 1)
    assert s.gyro_unused == 1 and s.gyro == 8


def test_a_wrapping_16_bit_counter_is_unwrapped(sim_run):
    truth, res = sim_run
    log = res.log
    ticks = log.ticks.astype(np.int64) + 65_000  # near the top of the register: it wraps
    raw = np.mod(ticks, 2**16)
    assert np.any(np.diff(raw, axis=0) < -30_000)
    cfg = OdometryConfig.for_robot(truth)
    plain, wrapped, naive = (OdometryNode(cfg), OdometryNode(cfg, counter_bits=16),
                             OdometryNode(cfg))
    for i in range(log.enc_t.size):
        plain.encoder(log.enc_t[i], ticks[i])
        wrapped.encoder(log.enc_t[i], raw[i])
        naive.encoder(log.enc_t[i], raw[i])
    np.testing.assert_array_equal(wrapped.latest.pose, plain.latest.pose)
    assert np.linalg.norm(naive.latest.pose[:2] - plain.latest.pose[:2]) > 0.1
    with pytest.raises(InputError, match="16-bit"):
        OdometryNode(cfg, counter_bits=16).encoder(0.0, [70_000, 0, 0])
    with pytest.raises(InputError, match="counter_bits"):
        OdometryNode(cfg, counter_bits=12)
    with pytest.raises(InputError, match="integers"):
        OdometryNode(cfg).encoder(0.0, [0.5, 0, 0])


def test_a_gap_predicts_only_and_the_covariance_grows(sim_run):
    truth, res = sim_run
    log = res.log
    cfg = OdometryConfig.for_robot(truth)  # max_interval_s 0.25
    full = OdometryNode(cfg)
    holey = OdometryNode(cfg)
    out_full = _encoders(full, log)
    rows = [i for i in range(log.enc_t.size) if not 300 < i < 340]  # 0.4 s without samples
    out_holey = _encoders(holey, log, rows)
    after = next(o for o in out_holey if o.t == log.enc_t[340])
    before = next(o for o in out_holey if o.t == log.enc_t[300])
    assert after.gap
    assert holey.summary.gaps == 1 and full.summary.gaps == 0
    ref = out_full[340]
    assert np.trace(after.pose_cov) > np.trace(before.pose_cov)
    assert np.trace(after.pose_cov) > 2.0 * np.trace(ref.pose_cov)
    assert np.trace(after.twist_cov) > 100.0 * np.trace(ref.twist_cov)
    # the filter resumes: the final covariance stays above the gap-free one
    assert np.trace(holey.latest.pose_cov) > np.trace(full.latest.pose_cov)
    # a short hole (60 ms) is an ordinary, longer interval
    short = OdometryNode(cfg)
    _encoders(short, log, [i for i in range(log.enc_t.size) if not 300 < i < 306])
    assert short.summary.gaps == 0


def test_replaying_a_log_is_pushing_its_messages(sim_run):
    truth, res = sim_run
    log = res.log
    cfg = OdometryConfig.for_robot(truth, gyro=GyroNoise())
    run = run_odometry(log, cfg)
    node = OdometryNode(cfg)
    msgs = [(t, 1, EncoderSample(t, tuple(int(v) for v in c)))
            for t, c in zip(log.enc_t, log.ticks, strict=True)]
    msgs += [(t, 0, GyroSample(t, z)) for t, z in zip(log.gyro_t, log.gyro_z, strict=True)]
    outs = [node.push(m) for _, _, m in sorted(msgs, key=lambda m: (m[0], m[1]))]
    outs.append(node.flush())
    got = [o for o in outs if o is not None]
    assert len(got) == log.enc_t.size == len(run.track)
    np.testing.assert_array_equal(np.array([o.pose for o in got]), run.track.pose)
    np.testing.assert_array_equal(np.array([o.pose_cov for o in got]), run.track.pose_cov)
    s = run.summary
    assert s.messages == log.enc_t.size + log.gyro_t.size and s.dropped == 0
    assert s.distance_m == pytest.approx(float(np.sum(np.hypot(*np.diff(res.truth_enc_pose[:, :2],
                                                                         axis=0).T))), rel=0.01)
    with pytest.raises(InputError, match="unknown message"):
        node.push("hello")  # type: ignore[arg-type]


def test_the_replay_checks_the_log(sim_run):
    truth, res = sim_run
    cfg = OdometryConfig.for_robot(truth)
    renamed = dataclasses.replace(res.log, wheel_names=("a", "b", "c"))
    with pytest.raises(WheelMismatchError, match="not in the log"):
        run_odometry(renamed, cfg)
    short = RunLog("one", truth.wheel_names, np.zeros(1), np.zeros((1, 3)))
    with pytest.raises(InputError, match="at least 2"):
        run_odometry(short, cfg)
    # wheels listed in another order are matched by name
    order = [2, 0, 1]
    shuffled = dataclasses.replace(res.log, wheel_names=tuple(res.log.wheel_names[i]
                                                              for i in order),
                                   ticks=res.log.ticks[:, order])
    np.testing.assert_array_equal(run_odometry(shuffled, cfg).track.pose,
                                  run_odometry(res.log, cfg).track.pose)


def test_a_published_track_has_positive_definite_covariances():
    """The filter's pose covariance starts at zero; the published one is floored, and the
    floor changes nothing once the covariance has grown."""
    from calib.odometry.track import COVARIANCE_FLOOR, OdometryTrack

    n = 4
    pose_cov = np.zeros((n, 3, 3))
    pose_cov[1] = np.diag([1e-14, -1e-18, 0.0])  # rank-deficient, rounding below zero
    pose_cov[3] = np.array([[4e-4, 1e-4, 0.0], [1e-4, 3e-4, 0.0], [0.0, 0.0, 1e-3]])
    track = OdometryTrack(np.arange(n) * 0.01, np.zeros((n, 3)), np.zeros((n, 3)), pose_cov,
                          pose_cov.copy())
    out = track.publishable()
    for c in (out.pose_cov, out.twist_cov):
        assert np.all(np.linalg.eigvalsh(c).min(axis=1) >= COVARIANCE_FLOOR * (1 - 1e-9))
        np.testing.assert_array_equal(c[3], pose_cov[3])
    assert out.topic == track.topic and out.frame_id == track.frame_id
