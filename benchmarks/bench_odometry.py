"""Odometry EKF throughput: the filterpy path (the streaming node) against the batched path.

Simulates ``--runs`` runs of the standard OMR IV scenario (1 % slip, 100 Hz encoders, 200 Hz
gyro), filters each one message by message through :class:`calib.odometry.node.OdometryNode`
(filterpy) and all of them at once through :func:`calib.odometry.batch.run_batch`, checks that
they agree, and prints both throughputs (encoder intervals per second, aggregated over the runs),
their ratio and the node's messages per second.

    python benchmarks/bench_odometry.py [--runs 100] [--duration 10] [--no-gyro]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from calib.odometry.batch import run_batch
from calib.odometry.ekf import GyroNoise, OdometryConfig
from calib.odometry.node import run_odometry
from calib.robot import Robot
from sim import GyroSettings, SensorSettings, SlipSettings, exciting, simulate_run
from sim.validation import shared_truth


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds per run")
    ap.add_argument("--no-gyro", action="store_true")
    a, _ = ap.parse_known_args()
    nominal = Robot.nominal_omr4()
    truth = shared_truth(nominal, np.random.default_rng(0))
    gyro = not a.no_gyro
    sensors = SensorSettings(gyro=GyroSettings() if gyro else None)
    logs = []
    for i in range(a.runs):
        rng = np.random.default_rng(100 + i)
        logs.append(simulate_run(nominal, truth, exciting(rng, a.duration), a.duration, rng,
                                 sensors, SlipSettings(slip_sigma=0.01)).log)
    config = OdometryConfig.for_robot(truth, gyro=GyroNoise() if gyro else None)
    steps = sum(log.enc_t.size - 1 for log in logs)

    t0 = time.perf_counter()
    single = [run_odometry(log, config) for log in logs]
    t_single = time.perf_counter() - t0
    messages = sum(r.summary.messages for r in single)

    t0 = time.perf_counter()
    batched = run_batch(logs, config)
    t_batch = time.perf_counter() - t0

    diff = max(float(np.max(np.abs(s.track.pose - b.track.pose)))
               for s, b in zip(single, batched, strict=True))
    what = "encoders + gyro" if gyro else "encoders"
    print(f"odometry EKF, {a.runs} runs of {a.duration:.0f} s, {what}, {steps} encoder intervals")
    print(f"{'path':>16} {'seconds':>9} {'intervals/s':>12}")
    print(f"{'filterpy (node)':>16} {t_single:9.2f} {steps / t_single:12.0f}")
    print(f"{'batched numpy':>16} {t_batch:9.2f} {steps / t_batch:12.0f}")
    print(f"ratio batched / filterpy: {t_single / t_batch:.1f}x   "
          f"(largest pose difference {diff:.1e} m)")
    print(f"streaming node: {messages / t_single:.0f} messages/s ({messages} messages)")


if __name__ == "__main__":
    main()
