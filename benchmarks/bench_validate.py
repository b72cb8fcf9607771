"""``omnical validate``: the issue-9 figures of the Monte Carlo batch.

Bound. ``--robots`` (200, the documented full run) robots of the standard scenario
(``sim/scenarios/standard.yaml``: skews +-3 deg, shared radius and arm +-2 %, 60 s exciting
run, 0.5 mm / 0.1 deg mocap, 1 % white slip), both models: per parameter the RMSE of the
estimates, the root-mean-square Cramer-Rao bound, their ratio (target <= 1.5) and the coverage
of the reported 95 % intervals (target 90-98 %) with its binomial standard error, and the
held-out odometry improvement.

Speed-up. The same ``--speed-robots`` batch with 1 worker (in process) and 2 worker processes:
wall-clock times, speed-up (target >= 1.6 on 2 free cores) and whether the rows are identical
(every column but the timings), and the time per robot.

    python benchmarks/bench_validate.py [--robots 200] [--speed-robots 8] [--seed 2026]
                                        [--results DIR [--resume]] [--skip-speed]

``--results DIR --resume`` continues (or re-summarises) a bound batch kept in DIR.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

from sim.validation import (
    BatchResult,
    load_scenario,
    read_table,
    run_validation,
    timing_column,
)

COVERAGE_RANGE = (0.90, 0.98)
RATIO_MAX = 1.5


def print_bound(result: BatchResult) -> bool:
    """Print the bound table of a batch; whether every parameter meets the targets."""
    point = result.summary["points"][0]
    ok_all = True
    for model, s in point["models"].items():
        print(f"\n{model} model: {s['ok']} of {s['robots']} robots reliable "
              f"({s['unreliable']} unreliable, {s['failed']} failed)")
        # binomial standard error of a coverage over the reliable robots
        n_ok = max(int(s["ok"]), 1)
        print(f"  {'parameter':<10} {'unit':<4} {'RMSE':>10} {'bound':>10} {'RMSE/bound':>10} "
              f"{'coverage':>9} {'+-SE':>6}  target")
        for name, v in s["parameters"].items():
            good = (v["rmse_over_crb"] <= RATIO_MAX
                    and COVERAGE_RANGE[0] <= v["coverage_95"] <= COVERAGE_RANGE[1])
            ok_all &= good
            print(f"  {name:<10} {v['unit']:<4} {v['rmse']:10.3g} {v['crb']:10.3g} "
                  f"{v['rmse_over_crb']:10.3f} {v['coverage_95']:9.1%} "
                  f"{math.sqrt(v['coverage_95'] * (1 - v['coverage_95']) / n_ok):6.1%}  "
                  f"{'ok' if good else 'MISSED'}")
    odo = point["odometry"]
    print("\nheld-out final position error, median over robots (mm); improvement over nominal")
    for kind, label in (("dr_final", "dead reckoning"), ("ekf_final", "EKF")):
        med, gain = odo[f"{kind}_median_m"], odo[f"{kind}_improvement"]
        print(f"  {label:<15} " + ", ".join(
            f"{r} {med[r] * 1e3:.2f}" + (f" ({gain[r]:.1f}x)" if r in gain else "")
            for r in med))
    print(f"time per robot (one process): {point['seconds_per_robot']:.2f} s")
    return ok_all


def speed_up(n: int, seed: int) -> tuple[float, bool]:
    """Run one batch with 1 and 2 workers; print times; return (speed-up, identical)."""
    scenario = load_scenario("standard")
    times, tables = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for workers in (1, 2):
            t0 = time.perf_counter()
            res = run_validation(scenario, n, seed, Path(tmp) / f"w{workers}", workers=workers,
                                 quiet=True)
            times[workers] = time.perf_counter() - t0
            tables[workers] = {c: v for c, v in read_table(res.table).items()
                               if not timing_column(c)}
            print(f"  {workers} worker{'s' if workers > 1 else ''}: {times[workers]:.1f} s, "
                  f"{times[workers] / n:.2f} s per robot")
    same = tables[1] == tables[2]
    s = times[1] / times[2]
    print(f"  speed-up {s:.2f}x (target 1.6x on 2 free cores); rows identical: {same}")
    return s, same


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; exit 1 if a target is missed or the rows differ."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robots", type=int, default=200)
    ap.add_argument("--speed-robots", type=int, default=8)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--workers", type=int, default=2, help="workers of the bound batch (2)")
    ap.add_argument("--results", type=Path, help="keep the bound batch in this folder")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args(argv)

    print(f"bound: {args.robots} robots of the standard scenario, seed {args.seed}, "
          f"{args.workers} workers")
    with tempfile.TemporaryDirectory() as tmp:
        folder = args.results or Path(tmp) / "bound"
        t0 = time.perf_counter()
        res = run_validation(load_scenario("standard"), args.robots, args.seed, folder,
                             workers=args.workers, resume=args.resume)
        wall = time.perf_counter() - t0
        print(f"{res.computed} robots computed, {res.resumed} resumed, {wall:.0f} s wall")
        good = print_bound(res)
    same = True
    if not args.skip_speed:
        print(f"\nspeed-up: {args.speed_robots} robots of the standard scenario")
        _, same = speed_up(args.speed_robots, args.seed + 1)
    return 0 if good and same else 1


if __name__ == "__main__":
    sys.exit(main())
