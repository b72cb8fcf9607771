"""``omnical validate``: a Monte Carlo batch of random robots from a scenario, and sweeps.

Each robot of the scenario (a bundled name: standard, noisy-mocap, heavy-slip, short-runs,
large-skews, marker-offset; or a YAML file) is drawn, simulated, calibrated with both models,
bounded by the Cramer-Rao bound, dead-reckoned and filtered on a held-out run with the nominal,
calibrated and true robots. RESULTS_DIR receives one row file per robot as soon as it is done
(robots/), then results.parquet, summary.json, plots and index.html. The rows are the same for
the same seed whatever the workers or the scheduler. A batch that was interrupted continues
with --resume (same scenario and seed); a robot whose calibration fails is recorded with its
reason.

Every size is checked before the batch starts: a scenario's rates and lengths against their
limits, the robots (at most 100000 a point) and the memory the robots need on this machine.
A batch that fails or is interrupted before its first robot is done leaves no RESULTS_DIR
behind; the worker processes end with the program (also when it is killed).

Exit codes: 0 done, 2 bad input (scenario, options, a non-empty RESULTS_DIR without --resume,
a size that does not fit), 130 interrupted, 143 terminated.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calib.cli.common import (
    check_outputs,
    command_inputs,
    deferred_argument,
    deferred_type,
    emit_json,
    nonnegative_int,
    positive_int,
)

if TYPE_CHECKING:
    from sim.validation import BatchResult


def _scenario_names() -> str:
    """The bundled scenarios, for the help (:mod:`sim.validation` and dask load only then)."""
    from sim.validation import scenario_names

    return ", ".join(scenario_names())


def _count_type(flag: str, bound: str) -> Callable[[str], int]:
    """A positive count at most ``sim.validation.<bound>`` (loaded when the flag is given)."""
    def make() -> Callable[[str], int]:
        import sim.validation

        return positive_int(flag, getattr(sim.validation, bound))

    return deferred_type(flag, make)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``validate`` subcommand to the ``omnical`` parser."""
    p = subparsers.add_parser(
        "validate", help="Monte Carlo validation batch: error against the bound, coverage",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    deferred_argument(p, "--scenario", default="standard", metavar="FILE|NAME",
                      is_default=False, resolve=_scenario_names,
                      help="scenario YAML file or bundled name ({default}); default standard")
    p.add_argument("--robots", type=_count_type("--robots", "MAX_ROBOTS"), required=True,
                   metavar="N", help="robots (per sweep point)")
    p.add_argument("--seed", type=nonnegative_int("--seed"), required=True, metavar="S",
                   help="batch seed (robot i uses child i of SeedSequence(S))")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_count_type("--workers", "MAX_LOCAL_WORKERS"),
                       metavar="K",
                       help="local worker processes (default: the number of CPUs; 1 runs "
                            "in this process)")
    where.add_argument("--scheduler", metavar="local:K|ADDRESS",
                       help="run on Dask: local:K starts a LocalCluster of K processes, "
                            "tcp://HOST:8786 uses an existing cluster")
    p.add_argument("--sweep", metavar="NAME=V1,V2,...",
                   help="sweep one of run_length (s), mocap_noise (mm), slip (relative), "
                        "skew_size (deg); replaces the scenario file's sweep")
    p.add_argument("--resume", action="store_true",
                   help="continue the batch in RESULTS_DIR (same scenario and seed)")
    p.add_argument("-o", "--output", required=True, metavar="RESULTS_DIR",
                   help="results folder (new or empty, or the batch to --resume)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``omnical validate`` from parsed arguments; returns the exit code."""
    from sim.validation import (  # the batch machinery (dask, the estimators) loads here
        load_scenario,
        parse_scheduler,
        parse_sweep_option,
        run_validation,
    )

    scenario = load_scenario(args.scenario)
    if args.sweep:
        name, values = parse_sweep_option(args.sweep)
        scenario = scenario.with_sweep(name, values)
    if args.scheduler:
        parse_scheduler(args.scheduler)
    out = Path(args.output)
    check_outputs(command_inputs((), (args.scenario,)), [(out, "folder")])
    workers = args.workers or os.cpu_count() or 1
    scenario_file = [args.scenario] if Path(args.scenario).exists() else []
    result = run_validation(scenario, args.robots, args.seed, out, workers=workers,
                            scheduler=args.scheduler, resume=args.resume, quiet=args.quiet,
                            inputs=scenario_file)
    if not args.quiet:
        for line in headline(result):
            print(line, file=sys.stderr)
    if args.json:
        emit_json(json_summary(result))
    return 0


def headline(result: BatchResult) -> list[str]:
    """Lines for stderr: where the results are and, per model, the worst ratio and coverage."""
    lines = [f"validate: {result.computed} robots computed, {result.resumed} resumed; "
             f"results in {result.results_dir} (index.html)"]
    for point in result.summary["points"]:
        tag = "" if point["sweep_value"] is None else f" at {point['sweep_value']:g}"
        for model, s in point["models"].items():
            pars = s["parameters"].values()
            ratios = [v["rmse_over_crb"] for v in pars]
            cover = [v["coverage_95"] for v in pars]
            lines.append(f"validate: {model}{tag}: {s['ok']}/{s['robots']} reliable, "
                         f"RMSE/bound {min(ratios):.2f}-{max(ratios):.2f}, "
                         f"coverage {min(cover):.1%}-{max(cover):.1%}")
    return lines


def json_summary(result: BatchResult) -> dict[str, Any]:
    """The ``--json`` document: the summary, the files and the robot counts."""
    return {**result.summary, "results_dir": str(result.results_dir),
            "files": [str(f) for f in result.files], "computed": result.computed,
            "resumed": result.resumed}
