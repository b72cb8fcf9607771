"""The entry point (:func:`run_validation`): a batch from its scenario to its results folder."""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib.budget import check_count
from calib.errors import InputError
from calib.files import atomic_write, is_within, same_file
from calib.json_types import to_json_types
from calib.types import (
    PathLike,
)
from sim.validation.page import plot_bound, plot_normalised, plot_odometry, plot_sweep, write_page
from sim.validation.scenario import Scenario
from sim.validation.scheduling import (
    MAX_LOCAL_WORKERS,
    BatchProgress,
    OnRow,
    Task,
    batch_tasks,
    check_batch_memory,
    check_batch_size,
    execute,
    parse_scheduler,
)
from sim.validation.store import (
    BATCH_FILE,
    RESULTS_CSV,
    RESULTS_PARQUET,
    ROBOTS_DIR,
    SUMMARY_FILE,
    prepare_results_dir,
    read_row,
    read_rows,
    remove_new_batch,
    row_failed,
    write_row,
    write_table,
)
from sim.validation.summary import summarise_batch


# ---------------------------------------------------------------------------- entry point
@dataclass(frozen=True)
class BatchResult:
    """What :func:`run_validation` wrote and found.

    Attributes
    ----------
    results_dir : Path
    table : Path
        ``results.parquet`` (or ``results.csv`` without pyarrow).
    summary : dict
        The content of ``summary.json``.
    computed, resumed : int
        Robots computed now, and robots found done in the folder.
    files : list of Path
        Every file written beside the robot rows.
    """

    results_dir: Path
    table: Path
    summary: dict[str, Any]
    computed: int
    resumed: int
    files: list[Path]


def output_names(scenario: Scenario) -> list[str]:
    """Names (relative to the results folder) of the files a batch of ``scenario`` writes
    beside its ``robots/`` rows."""
    names = [BATCH_FILE, SUMMARY_FILE, RESULTS_PARQUET, RESULTS_CSV, "index.html",
             "normalised.png", "odometry.png"]
    points = scenario.points
    names += ["bound.png"] if scenario.sweep_parameter is None else \
        [f"bound_p{k}.png" for k in range(len(points))] + [f"sweep_{scenario.sweep_parameter}.png"]
    return names


def check_inputs_outside(results_dir: PathLike, scenario: Scenario,
                         inputs: Iterable[PathLike]) -> None:
    """Refuse a batch whose results folder would write over one of its inputs.

    An input (the scenario file) may lie in the results folder, but not where a batch writes:
    ``robots/`` or a name of :func:`output_names`.

    Raises
    ------
    InputError
        Naming the input.
    """
    out = Path(results_dir)
    targets = [out / n for n in output_names(scenario)]
    for item in inputs:
        f = Path(item)
        if not f.exists():
            continue
        if is_within(f, out / ROBOTS_DIR) or any(same_file(f, t) for t in targets if
                                                  t.exists()) or is_within(out, f):
            raise InputError(f"{f}: is an input of this command, and the batch in {out} would "
                             "write over it; move it out of the results folder")


def run_validation(scenario: Scenario, n_robots: int, seed: int, results_dir: PathLike, *,
                   workers: int = 1, scheduler: str | None = None, resume: bool = False,
                   progress: BatchProgress | None = None, quiet: bool = False,
                   on_row: OnRow | None = None, inputs: Iterable[PathLike] = ()
                   ) -> BatchResult:
    """Run a validation batch into ``results_dir`` and write its table, summary, plots and page.

    Parameters
    ----------
    scenario : Scenario
        With or without a sweep.
    n_robots : int
        Robots per sweep point (>= 1).
    seed : int
        Batch seed (>= 0): robot ``i`` uses :func:`robot_seed` ``(seed, i)``.
    results_dir : path-like
        Created if missing; must be empty unless ``resume``.
    workers, scheduler
        Where the robots run (:func:`execute`).
    resume : bool
        Continue the batch already in ``results_dir`` (same scenario and seed), computing only
        the robots without a row file.
    progress : BatchProgress, optional
        Default: a bar on stderr unless ``quiet``.
    on_row : callable, optional
        Also called with each new row after it is written (tests use it to interrupt a batch).
    inputs : iterable of path-like
        Files the batch reads (its scenario file): none may be where the batch writes
        (:func:`check_inputs_outside`).

    Returns
    -------
    BatchResult

    Raises
    ------
    InputError
        For bad counts (beyond :data:`MAX_ROBOTS` and :data:`MAX_TASKS` too), robots that would
        not fit in memory (:func:`check_batch_memory`), an input where the batch writes, a
        results folder that is not empty without ``resume``, or one from another scenario or
        seed with it. A batch that fails (or is interrupted) before its first robot is done
        leaves no results folder behind (an existing folder as it was).
    """
    if isinstance(n_robots, bool) or not isinstance(n_robots, int) or n_robots < 1:
        raise InputError(f"robots must be a positive integer, got {n_robots!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    if scheduler is not None:
        parse_scheduler(scheduler)
    check_batch_size(scenario, n_robots)
    if scheduler is None:
        check_count(workers, MAX_LOCAL_WORKERS, "workers")
        check_batch_memory(scenario, n_robots * len(scenario.points), workers)
    out = Path(results_dir)
    check_inputs_outside(out, scenario, inputs)
    created = not out.exists()
    fresh = created or (out.is_dir() and not any(out.iterdir()))
    done = prepare_results_dir(out, scenario, seed, resume)
    for name in sorted(done):
        read_row(out / ROBOTS_DIR / name)  # each row whole and of its shape, before any work
    written = 0
    try:
        tasks = batch_tasks(scenario, n_robots)
        todo = [t for t in tasks if t.file_name not in done]
        bar = progress or BatchProgress(len(tasks), len(tasks) - len(todo), quiet=quiet)

        def keep(task: Task, row: dict[str, Any]) -> None:
            nonlocal written
            write_row(out, task, row)
            written += 1
            bar.advance(row_failed(row))
            if on_row is not None:
                on_row(task, row)

        execute(todo, seed, keep, workers, scheduler)
    except BaseException:
        if fresh and not written:
            remove_new_batch(out, created)
        raise
    wanted = {t.file_name for t in tasks}
    rows = [r for r in read_rows(out)
            if Task(r["point"], None, scenario, r["robot"]).file_name in wanted]
    table = write_table(out, rows)
    summary = summarise_batch(rows, scenario)
    summary.update({"seed": seed, "robots_per_point": n_robots, "table": table.name})
    figures: list[tuple[str, str]] = []
    for k, point in enumerate(summary["points"]):
        sub = [r for r in rows if r["point"] == k]
        tag = "" if point["sweep_value"] is None else f"_p{k}"
        label = "" if point["sweep_value"] is None else \
            f" ({scenario.sweep_parameter} = {point['sweep_value']:g})"
        plot_bound(point, out / f"bound{tag}.png")
        figures.append((f"bound{tag}.png", f"RMSE over the bound and coverage{label}"))
        if k == 0 or scenario.sweep_parameter is None:
            plot_normalised(sub, point_scenario(scenario, k), out / "normalised.png")
            plot_odometry(sub, out / "odometry.png")
            figures += [("normalised.png", f"normalised errors{label}"),
                        ("odometry.png", f"held-out odometry{label}")]
    if scenario.sweep_parameter is not None:
        name = f"sweep_{scenario.sweep_parameter}.png"
        plot_sweep(summary, scenario, out / name)
        figures.insert(0, (name, f"error against {scenario.sweep_parameter}, beside the bound"))
    with atomic_write(out / SUMMARY_FILE) as fh:
        json.dump(to_json_types(summary, nonfinite="null"), fh, indent=2, allow_nan=False)
    page = write_page(out, scenario, summary, figures, [table.name, SUMMARY_FILE, BATCH_FILE])
    files = [table, out / SUMMARY_FILE, *[out / f for f, _ in figures], page]
    return BatchResult(out, table, summary, len(todo), len(tasks) - len(todo), files)


def point_scenario(scenario: Scenario, k: int) -> Scenario:
    """The scenario of sweep point ``k`` (the scenario itself without a sweep)."""
    return scenario.points[k][1]
