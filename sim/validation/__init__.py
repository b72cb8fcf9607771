"""Synthetic validation: the standard scenario, an error study over seeds, and the Monte Carlo
batches of ``omnical validate``.

The standard scenario (issue 4): OMR IV, true skews within +-3 deg, one radius and one arm
within +-2 % (the shared model), an exciting run, 100 Hz encoders at 28 000 ticks/rev, 100 Hz
mocap with 0.5 mm / 0.1 deg noise, 1 % white wheel slip per 1 kHz step. The benchmarks, the
notebooks and the tests use these functions so they all mean the same scenario.

Monte Carlo batches (issue 9)
-----------------------------
A :class:`Scenario` (bundled by name from ``sim/scenarios/*.yaml`` or read from a YAML file by
:func:`load_scenario`) says how random robots are drawn (skews, radii, arms, marker offset),
simulated (run length, mocap noise, slip) and calibrated (models, back end), and optionally a
sweep of one of :data:`SWEEP_PARAMETERS`. :func:`run_validation` runs ``N`` robots per sweep
point: each is simulated, calibrated with every model, bounded (:func:`cramer_rao_bound`),
dead-reckoned and filtered (EKF) on a held-out run with the nominal, calibrated and true robots
(:func:`run_robot`). Robot ``i`` draws from child ``i`` of ``SeedSequence(seed)``, so the rows
do not depend on the number of workers or on the scheduler: in process, a process pool, or a
Dask cluster (:func:`execute`). Each row is written atomically to ``RESULTS_DIR/robots/`` as
soon as it is done; ``resume`` computes only the missing ones. The rows are gathered into
``results.parquet`` (``results.csv`` without pyarrow), summarised in ``summary.json``
(:func:`summarise_batch`: RMSE against the bound, coverage of the 95 % intervals, odometry
improvement), plotted, and shown by ``index.html``.

The package, one concern a module: :mod:`~sim.validation.study` (the standard scenario and the
error study), :mod:`~sim.validation.scenario` (scenario files), :mod:`~sim.validation.robots`
(one robot's pipeline), :mod:`~sim.validation.scheduling` (tasks, workers, Dask),
:mod:`~sim.validation.store` (the results folder), :mod:`~sim.validation.summary`,
:mod:`~sim.validation.page` (plots and ``index.html``) and :mod:`~sim.validation.batch`
(:func:`run_validation`).
"""

from __future__ import annotations

from sim.validation.batch import (
    BatchResult,
    check_inputs_outside,
    output_names,
    point_scenario,
    run_validation,
)
from sim.validation.page import (
    PARAMETER_COLUMNS,
    draw_normalised,
    parameter_table,
    plot_bound,
    plot_normalised,
    plot_odometry,
    plot_sweep,
    write_page,
)
from sim.validation.robots import (
    draw_robot,
    ekf_final_errors,
    parameter_names,
    robot_seed,
    run_robot,
    scenario_sensors,
)
from sim.validation.scenario import (
    MAX_FIELDS,
    MAX_ROBOTS,
    MAX_TASKS,
    ODOMETRY_ROBOTS,
    SCENARIO_DIR,
    SWEEP_PARAMETERS,
    SWEEP_UNITS,
    Z95,
    Scenario,
    load_scenario,
    parse_sweep_option,
    scenario_from_mapping,
    scenario_names,
)
from sim.validation.scheduling import (
    BYTES_PER_ENCODER_SAMPLE,
    BYTES_PER_MOCAP_SAMPLE,
    BYTES_PER_PROCESS,
    BYTES_PER_SIMULATED_S,
    CONNECT_TIMEOUT_S,
    MAX_LOCAL_WORKERS,
    SCHEDULER_SCHEMES,
    BatchProgress,
    OnRow,
    Task,
    batch_tasks,
    check_batch_memory,
    check_batch_size,
    execute,
    parse_scheduler,
    probe_scheduler,
    robot_memory,
    run_task,
)
from sim.validation.store import (
    BATCH_FILE,
    RESULTS_CSV,
    RESULTS_PARQUET,
    ROBOTS_DIR,
    SUMMARY_FILE,
    code_fingerprint,
    columns_of,
    prepare_results_dir,
    read_row,
    read_rows,
    read_table,
    row_failed,
    row_file_name,
    timing_column,
    write_row,
    write_table,
)
from sim.validation.study import (
    REPORT_NAMES,
    REPORT_UNITS,
    SeedOutcome,
    error_study,
    naive_fit,
    run_seed,
    shared_truth,
    standard_scenario,
    summarise,
)
from sim.validation.summary import (
    report_scale,
    summarise_batch,
    summarise_model,
    summarise_odometry,
)

__all__ = [
    "BATCH_FILE",
    "BYTES_PER_ENCODER_SAMPLE",
    "BYTES_PER_MOCAP_SAMPLE",
    "BYTES_PER_PROCESS",
    "BYTES_PER_SIMULATED_S",
    "CONNECT_TIMEOUT_S",
    "MAX_FIELDS",
    "MAX_LOCAL_WORKERS",
    "MAX_ROBOTS",
    "MAX_TASKS",
    "ODOMETRY_ROBOTS",
    "PARAMETER_COLUMNS",
    "REPORT_NAMES",
    "REPORT_UNITS",
    "RESULTS_CSV",
    "RESULTS_PARQUET",
    "ROBOTS_DIR",
    "SCENARIO_DIR",
    "SCHEDULER_SCHEMES",
    "SUMMARY_FILE",
    "SWEEP_PARAMETERS",
    "SWEEP_UNITS",
    "Z95",
    "BatchProgress",
    "BatchResult",
    "OnRow",
    "Scenario",
    "SeedOutcome",
    "Task",
    "batch_tasks",
    "check_batch_memory",
    "check_batch_size",
    "check_inputs_outside",
    "code_fingerprint",
    "columns_of",
    "draw_normalised",
    "draw_robot",
    "ekf_final_errors",
    "error_study",
    "execute",
    "load_scenario",
    "naive_fit",
    "output_names",
    "parameter_names",
    "parameter_table",
    "parse_scheduler",
    "parse_sweep_option",
    "plot_bound",
    "plot_normalised",
    "plot_odometry",
    "plot_sweep",
    "point_scenario",
    "prepare_results_dir",
    "probe_scheduler",
    "read_row",
    "read_rows",
    "read_table",
    "report_scale",
    "robot_memory",
    "robot_seed",
    "row_failed",
    "row_file_name",
    "run_robot",
    "run_seed",
    "run_task",
    "run_validation",
    "scenario_from_mapping",
    "scenario_names",
    "scenario_sensors",
    "shared_truth",
    "standard_scenario",
    "summarise",
    "summarise_batch",
    "summarise_model",
    "summarise_odometry",
    "timing_column",
    "write_page",
    "write_row",
    "write_table",
]
