"""Pose fixes through ``calibrate``: the issue-10 figures for start and end poses only.

``--robots`` (120) simulated robots of the shared model (skews +-3 deg, radius and arm +-2 %),
each driven on 8 open runs (directions over a half turn on a 4 m floor, every other one
turning, as ``omnical plan --reference fixes`` lays them out) and calibrated by ``calibrate``
(graph, shared) from the start and end poses alone, measured at 2 mm / 0.5 deg. Per parameter:
the RMSE against the root-mean-square Cramer-Rao bound of the same fixes (target <= 1.5), the
reported std against the empirical spread (target within 30 %), the coverage of the reported
95 % intervals and the share of robots whose std the run-to-run check inflated. Then the same
robots calibrated with their 200 Hz gyro as well (``--gyro``: 0.002 rad/s per sample, a bias of
0.005 rad/s per run, estimated with the gyro's scale error and delay): the same figures against
the bound with the gyro, and the ratio of the reported std with the gyro to that without
(:mod:`sim.fix_study`). Two worker processes.

    python benchmarks/bench_fixes.py [--robots 120] [--seed 30000] [--fix-mm 2 --fix-deg 0.5]
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from multiprocessing import Pool

import numpy as np

from sim.fix_study import MODES, NAMES, fix_outcome, summarise_fixes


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
    job = partial(fix_outcome, fix_mm=args.fix_mm, fix_deg=args.fix_deg)
    with Pool(2) as pool:
        outcomes = pool.map(job, range(args.seed, args.seed + args.robots))
    wall = time.perf_counter() - t0
    summary = summarise_fixes(outcomes)
    print(f"pose fixes: {args.robots} robots x 8 open runs, start/end at {args.fix_mm:g} mm / "
          f"{args.fix_deg:g} deg; {wall:.1f} s wall on 2 workers")
    good = []
    for mode, title in zip(MODES, ("fixes", "fixes + gyro (200 Hz, 0.002 rad/s, bias 0.005 "
                                             "rad/s per run)"), strict=True):
        s = summary[mode]
        print(f"{title}: {s['reliable']} of {args.robots} reliable")
        print(f"  {'parameter':10s} {'RMSE/bound':>10s} {'reported/empirical':>18s} "
              f"{'coverage':>9s} {'inflated':>9s}")
        for k, name in enumerate(NAMES):
            print(f"  {name:10s} {s['rmse_over_bound'][k]:10.3f} "
                  f"{s['reported_over_empirical'][k]:18.3f} {s['coverage'][k]:8.1%} "
                  f"{s['inflated'][k]:8.1%}")
        good.append(bool(np.all(s["rmse_over_bound"] <= 1.5)
                         and np.all(np.abs(s["reported_over_empirical"] - 1) <= 0.3)
                         and s["reliable"] == args.robots))
    ratio = summary["std_ratio"]["gyro_over_fixes"]
    print("  reported std with the gyro / without: " + ", ".join(
        f"{n} {r:.3f}" for n, r in zip(NAMES, ratio, strict=True)))
    print("targets (RMSE within 1.5x of the bound, std within 30 % of the spread):",
          ", ".join(f"{'met' if g else 'MISSED'} ({m})" for g, m in zip(good, MODES,
                                                                        strict=True)))
    return 0 if all(good) else 1


if __name__ == "__main__":
    sys.exit(main())
