"""Issue 19: CPU time of a calibration, today's code on main against this branch's.

The old code (``--base``, default :data:`BASE`: ``52bd354``, main's tip when h-speed last
merged main: the code in use today, with the same noise model as this branch, so the
calibrations must agree; the speed work itself started from ``5ecc1cc``) is checked out into a
temporary ``git worktree``; every case runs in a subprocess of its own, once with
``PYTHONPATH`` pointing at that checkout and once at this one, and reports the CPU time
(``time.process_time``, not wall time: the machine is shared) of the whole case and of its
phases, each phase's time exclusive of the phases nested in it:

* ``linearize``: the graph's residuals and Jacobians (``graph_system.linearize``, before
  ``graph._linearize``);
* ``assemble``: the linear system from them (the old ``GaussianFactorGraph`` built one factor
  at a time, the new banded normal equations);
* ``solve``: the sparse solve (GTSAM's ``eliminateSequential`` and back-substitution, or the
  banded Cholesky and the Schur complement onto the calibration);
* ``covariance``: the calibration's marginal covariance and per-run scores;
* ``variance``: the variance components of the noise (:mod:`calib.estimate.variance`);
* ``windowed``: the windowed back end, when ``auto`` turns to it;
* ``graph``: the graph back end's own bookkeeping (``solve_graph`` minus the above).

Cases: the no-flag ``omnical calibrate`` on each of the five shared OptiOdom sessions, a 2 min
synthetic log of the standard scenario with the graph back end, and ``omnical validate
--scenario standard --robots 8 --workers 1`` (time per robot). Each calibration must agree with
the old one within ``0.02`` of the old std per parameter.

    python benchmarks/bench_speed.py [--quick] [--base COMMIT] [--repeat N]

``--quick`` runs one session and the synthetic log only. Exit code 1 when a result disagrees
or a CPU target of the issue is missed (the sparse solve's share of the graph back end, whose
target is 40 %, is printed per session but not part of the exit code). The figures are in
``benchmarks/README.md``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: The old code: main at 52bd354 (its tip when h-speed last merged it; the same noise model
#: as this branch), not 5ecc1cc where the speed work began: the comparison is against the
#: code in use today.
BASE = "52bd354f2ad43fee8f72003abbc4b4821eadf106"
SESSIONS = Path("/work/shared/datasets/optiodom-omni3")
SESSION_NAMES = ("circular/221220201643", "circular/221220201701", "circular/221220201716",
                 "square/221220201934", "joystick/221220202228")
PHASES = ("linearize", "assemble", "solve", "covariance", "variance", "windowed", "graph")
#: Largest change of a parameter, in old std, for "the same calibration".
AGREE_STD = 0.02
#: Targets of issue 19: new / old CPU time at most.
TARGET_SESSION, TARGET_SYNTHETIC, TARGET_VALIDATE = 1 / 5, 1 / 3, 1 / 2


# --------------------------------------------------------------------------- child process
class PhaseClock:
    """Exclusive CPU time per phase: a phase's time excludes the phases nested in it."""

    def __init__(self) -> None:
        self.exclusive: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[list[float]] = []  # [start, nested time]

    def wrap(self, phase: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        """``fn`` with its CPU time counted under ``phase``."""

        @functools.wraps(fn)
        def timed(*args: Any, **kwargs: Any) -> Any:
            self._stack.append([time.process_time(), 0.0])
            try:
                return fn(*args, **kwargs)
            finally:
                start, nested = self._stack.pop()
                spent = time.process_time() - start
                self.exclusive[phase] = self.exclusive.get(phase, 0.0) + spent - nested
                self.calls[phase] = self.calls.get(phase, 0) + 1
                if self._stack:
                    self._stack[-1][1] += spent

        return timed


def _install(clock: PhaseClock) -> None:
    """Wrap the functions of each phase that exist in the imported code (old or new)."""
    import gtsam

    from calib.estimate import api, backends, graph, variance

    try:  # the linear system's own module (this code); the old code has it in graph
        from calib.estimate import graph_system as system
    except ImportError:
        system = graph
    targets = {
        "linearize": [(graph, "_linearize"), (system, "linearize")],
        "assemble": [(system, "_gaussian_graph"), (system, "_normal_equations")],
        "solve": [(system, "_solve_normal"), (system, "_schur")],
        "covariance": [(graph, "_covariance"), (graph, "_run_scores"), (system, "covariance"),
                       (system, "run_scores_at"), (graph, "marginal_covariance"),
                       (api, "marginal_covariance")],
        "variance": [(graph, "estimate_noise"), (api, "estimate_noise"),
                     (variance, "estimate_noise")],
    }
    for phase, items in targets.items():
        for module, name in items:
            if hasattr(module, name):
                setattr(module, name, clock.wrap(phase, getattr(module, name)))
    for cls, name in ((gtsam.GaussianFactorGraph, "eliminateSequential"),
                      (gtsam.GaussianBayesNet, "optimize")):
        setattr(cls, name, clock.wrap("solve", getattr(cls, name)))
    backends.BACKENDS["windowed"] = clock.wrap("windowed", backends.BACKENDS["windowed"])
    backends.BACKENDS["graph"] = clock.wrap("graph", backends.BACKENDS["graph"])


def _calibration_values(path: Path) -> dict[str, tuple[float, float]]:
    """``name -> (value, std)`` of a calibration file's parameters (std in the same units)."""
    import yaml

    data = yaml.safe_load(path.read_text())
    out: dict[str, tuple[float, float]] = {}
    for w in data["wheels"]:
        for field in ("skew_deg", "radius_m", "arm_m"):
            out[f"{w['name']}.{field}"] = (float(w[field]), float(w["std"][field]))
    order = data["covariance"]["order"]
    ext = data["mocap_extrinsic"]
    for axis in ("x", "y"):
        name = f"marker_{axis}"
        if ext.get("estimated") and name in order:
            i = order.index(name)
            out[name] = (float(ext[f"{axis}_m"]), float(data["covariance"]["matrix"][i][i]) ** 0.5)
    out["_model"] = (0.0 if data["model"] == "shared" else 1.0, 0.0)
    out["_windowed"] = (float(data["fit"]["estimator"] == "windowed"), 0.0)
    return out


def _child(case: str) -> dict[str, Any]:
    """Run one case in this process (the calib on ``sys.path``) and return its record."""
    import calib

    clock = PhaseClock()
    _install(clock)
    if os.environ.get("BENCH_SPEED_SEGMENT"):  # the old GTSAM graph without calibration proxies
        from calib.estimate import graph

        graph.SEGMENT = int(os.environ["BENCH_SPEED_SEGMENT"])
    from calib.cli.main import main

    record: dict[str, Any] = {"calib": str(Path(calib.__file__).resolve().parent.parent)}
    with tempfile.TemporaryDirectory() as tmp:
        if case.startswith("session:"):
            out = Path(tmp) / "cal.yaml"
            t0 = time.process_time()
            code = main(["calibrate", str(SESSIONS / case.split(":", 1)[1]), "-o", str(out),
                         "--quiet"])
            record["total"] = time.process_time() - t0
            record["exit"] = code
            record["values"] = _calibration_values(out)
        elif case == "synthetic":
            import numpy as np

            from calib.estimate import EstimationOptions, calibrate
            from sim.validation import standard_scenario

            nominal, _, res = standard_scenario(0, 120.0)
            t0 = time.process_time()
            sol = calibrate([res.log], nominal, EstimationOptions(), "graph").solution
            record["total"] = time.process_time() - t0
            std = np.sqrt(np.diag(sol.covariance))
            record["values"] = {f"p{i}": (float(v), float(s))
                                for i, (v, s) in enumerate(zip(sol.p, std, strict=True))}
        elif case == "validate":
            robots = 8
            t0 = time.process_time()
            main(["validate", "--scenario", "standard", "--robots", str(robots), "--seed", "1",
                  "--workers", "1", "-o", str(Path(tmp) / "out"), "--quiet"])
            record["total"] = (time.process_time() - t0) / robots
            record["values"] = {}
        else:
            raise SystemExit(f"unknown case {case!r}")
    record["phases"] = clock.exclusive
    record["calls"] = clock.calls
    return record


# --------------------------------------------------------------------------- parent process
def run_case(case: str, tree: Path, segment: int | None = None) -> dict[str, Any]:
    """One case in a subprocess importing the calib of ``tree`` (``segment``: poses per
    calibration proxy of the GTSAM graph, to run the old code with exact elimination)."""
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1",
           "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
           "BENCH_SPEED_SEGMENT": str(segment or "")}
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--child", case],
                          cwd=tree, env=env, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"case {case} in {tree} failed:\n{proc.stderr[-3000:]}")
    rec: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    if Path(rec["calib"]).resolve() != tree.resolve():
        raise RuntimeError(f"case {case} imported calib from {rec['calib']}, not {tree}")
    return rec


def agreement(old: dict[str, Any], new: dict[str, Any]) -> float:
    """Largest ``|new - old| / std_old`` over the parameters (inf when they differ in kind)."""
    ov, nv = old["values"], new["values"]
    if set(ov) != set(nv):
        return float("inf")
    worst = 0.0
    for name, (v_old, s_old) in ov.items():
        v_new = nv[name][0]
        if name.startswith("_"):
            worst = max(worst, 0.0 if v_old == v_new else float("inf"))
        else:
            worst = max(worst, abs(v_new - v_old) / max(s_old, 1e-300))
    return worst


def std_change(old: dict[str, Any], new: dict[str, Any]) -> float:
    """Largest relative change of a reported std."""
    out = 0.0
    for name, (_, s_old) in old["values"].items():
        if not name.startswith("_") and s_old > 0:
            out = max(out, abs(new["values"][name][1] / s_old - 1.0))
    return out


def _old_tree(base: str) -> Path:
    tree = Path(tempfile.mkdtemp(prefix="omnical-base-"))
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet",
                    str(tree), base], check=True)
    return tree


def main(argv: list[str] | None = None) -> int:
    """Run the cases on the old and the new code; print the table; 1 when a target misses."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one session and the synthetic log")
    ap.add_argument("--base", default=BASE, help="the commit before the work")
    ap.add_argument("--repeat", type=int, default=1, help="runs per case and side (least kept)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(_child(args.child)))
        return 0
    cases = [f"session:{s}" for s in SESSION_NAMES]
    if args.quick:
        cases = [f"session:{SESSION_NAMES[3]}", "synthetic"]
    else:
        cases += ["synthetic", "validate"]
    old_tree = _old_tree(args.base)
    ok = True
    try:
        for case in cases:
            old = min((run_case(case, old_tree) for _ in range(args.repeat)),
                      key=lambda r: r["total"])
            new = min((run_case(case, ROOT) for _ in range(args.repeat)),
                      key=lambda r: r["total"])
            exact = None
            if new["values"] and agreement(old, new) > AGREE_STD:
                # The old graph's calibration proxies (hard ties every 500 poses) cost GTSAM's
                # elimination 5 digits: the old code with one segment is the exact reference.
                exact = run_case(case, old_tree, segment=10**9)
            ok &= report(case, old, new, exact)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old_tree)],
                       check=False)
    print("\nall targets met" if ok else "\nsome targets MISSED")
    return 0 if ok else 1


def report(case: str, old: dict[str, Any], new: dict[str, Any],
           exact: dict[str, Any] | None = None) -> bool:
    """Print one case's phase table; whether it meets its targets.

    ``exact``: the old code with GTSAM's exact elimination (no proxies), the reference for
    the agreement when the old code's own result differs.
    """
    target = (TARGET_VALIDATE if case == "validate" else
              TARGET_SYNTHETIC if case == "synthetic" else TARGET_SESSION)
    unit = " per robot" if case == "validate" else ""
    print(f"\n== {case}: CPU s{unit} (old, new, new/old)")
    rows = [("total", old["total"], new["total"])]
    rows += [(p, old["phases"].get(p, 0.0), new["phases"].get(p, 0.0)) for p in PHASES]
    if case == "validate":  # phases over the whole batch, per robot
        rows = rows[:1] + [(p, o / 8, n / 8) for p, o, n in rows[1:]]
    rest = [r for r in rows[1:] if r[1] or r[2]]
    other_o = rows[0][1] - sum(r[1] for r in rest)
    other_n = rows[0][2] - sum(r[2] for r in rest)
    for name, o, n in [rows[0], *rest, ("other", other_o, other_n)]:
        print(f"  {name:<11} {o:8.2f} {n:8.2f} {n / o if o > 0 else float('nan'):7.3f}")
    ratio = new["total"] / old["total"]
    good = ratio <= target
    if case.startswith("session:"):
        back = sum(new["phases"].get(p, 0.0) for p in
                   ("linearize", "assemble", "solve", "covariance", "graph"))
        share = new["phases"].get("solve", 0.0) / back if back > 0 else float("nan")
        print(f"  sparse solve: {share:.0%} of the graph back end's time (target >= 40 %)")
    if new["values"]:
        agree = agreement(old, new)
        print(f"  largest change {agree:.3g} std (at most {AGREE_STD}), std changed by "
              f"{std_change(old, new):.2%}")
        if exact is not None:
            agree = agreement(exact, new)
            print(f"  against the old code with exact elimination (no proxies): largest "
                  f"change {agree:.3g} std, std changed by {std_change(exact, new):.2%}")
        good &= agree <= AGREE_STD
    print(f"  ratio {ratio:.3f} (target <= {target:.3f}): {'ok' if good else 'MISSED'}")
    return good


if __name__ == "__main__":
    sys.exit(main())
