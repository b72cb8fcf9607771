"""Error against run length with 5 % white slip: the factor graph vs a naive whole-path fit.

The naive fit dead-reckons each run from its first mocap pose and fits the parameters to the
position error at every mocap stamp (what a one-off script does). Slip makes its residuals a
random walk, so longer runs do not help it; the graph models the slip per interval.

    python benchmarks/bench_slip.py [--seeds 5]
"""

from __future__ import annotations

import argparse

import numpy as np

from calib.estimate import EstimationOptions, NoiseModel, calibrate
from calib.robot import Robot
from sim.validation import naive_fit, standard_scenario

NOMINAL = Robot.nominal_omr4()
SCALE = np.array([1.0, 1.0, 1.0, 1 / 0.04, 1 / 0.2])  # rad, relative r, relative L


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=5)
    a = ap.parse_args()
    opts = EstimationOptions(noise=NoiseModel(slip_sigma=0.05))
    print(f"{'length s':>9} {'graph rel. error':>17} {'naive rel. error':>17}")
    for duration in (30.0, 60.0, 120.0):
        eg, en = [], []
        for seed in range(a.seeds):
            _, truth, res = standard_scenario(seed, duration, slip_sigma=0.05, nominal=NOMINAL)
            sol = calibrate([res.log], NOMINAL, opts, "graph").solution
            eg.append((sol.p - truth.params("shared")) * SCALE)
            en.append((naive_fit(res.log, NOMINAL) - truth.params("shared"))
                      * SCALE)
        rg = np.sqrt(np.mean(np.sum(np.square(eg), axis=1)))
        rn = np.sqrt(np.mean(np.sum(np.square(en), axis=1)))
        print(f"{duration:9.0f} {rg:17.3e} {rn:17.3e}", flush=True)


if __name__ == "__main__":
    main()
