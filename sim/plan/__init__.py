"""Calibration motion planning: motions that minimise the Cramer-Rao bound (``omnical plan``).

Two references, two kinds of plan:

- **mocap** (ground truth at every mocap stamp): one excitation. It is a waypoint list (the
  simulator's ``x y v omega`` rows, :func:`sim.trajectories.waypoints`): chords of the capture
  volume (a disc of radius ``max_extent_m`` round the start) from vertex to vertex on its edge,
  following a cyclic *pattern* of steps round the edge and turns while driving
  (:func:`pattern_waypoints`), each chord at the highest speed the wheel-speed limit allows over
  its heading sweep, with speed ramps at the acceleration limit. The search starts from the
  inscribed triangle, whose chords drive across each wheel of a 120-degree robot (the wheel
  being measured stands still, so its skew is seen against the slip of the other two), with a
  chord that turns about twice round for the arm (:data:`_MOCAP_STARTS`). The pattern is
  optimised by Nelder-Mead to minimise the mean log standard deviation of the Cramer-Rao bound
  over the calibration parameters (the log of their geometric mean, which does not depend on
  their units).
- **fixes** (ground truth only at the start and the end of each run, measured by hand on floor
  marks): a set of open runs from a mark, each a straight line in some body direction,
  optionally turning while it drives (the body sees the direction of travel sweep round: an arc
  in the body frame), ending where its end mark can be measured. The direction and turn of every
  run are optimised for the same criterion on the bound of start and end poses only.

The bound is that of the factor graph at the nominal robot, from noise-free logs of the planned
motion (:func:`noise_free_run`): :func:`calib.estimate.cramer_rao_bound`, for fixes on the runs
declared as pose fixes (:func:`fixes_bound`), as ``calibrate`` fits them.

A fixes plan may assume a yaw-rate gyro (:attr:`PlanNoise.gyro_sigma_radps`; ``calibrate
--reference fixes --gyro``): its runs are then optimised for the bound with the gyro, whose scale
error and per-run biases are estimated too. Those nuisance entries never enter the objective
or a predicted std: both use the model parameters' block of the bound (:func:`model_block`).
To show what the gyro buys, the plan is compared with the plan optimised without it (same
budget and seed; what ``omnical plan`` without ``--gyro`` gives) and with its own runs bounded
without the gyro (:func:`gyro_comparison`): with the gyro the optimiser turns every run as fast
as it may, which without the gyro bounds the skews worse than the plan made for no gyro
(``benchmarks/bench_plan.py`` measures both and the cost of a bound with the gyro).

Limits (:class:`PlanLimits`): the peak wheel speed ``max_i |w_i|`` (rad/s, nominal wheel matrix)
and the acceleration, taken as the larger of the world linear acceleration of the centre and the
tangential rim acceleration ``L |d omega / dt|`` of the rotation (m/s^2). For OMR IV they come from
the drive train (:func:`robot_limits`: the gear's 8000 rpm input speed over its 14:1 ratio, and
the acceleration the motors' continuous torque allows in the worst direction, from the power
study :func:`sim.power.max_admissible_accel`).

Every random choice takes a ``numpy.random.Generator``. Functions here are pure (no files); the
command line is :mod:`sim.cli.plan`. The package, one concern a module:

- :mod:`sim.plan.limits`: sizes and ranges checked before work, the drive's limits, motion peaks;
- :mod:`sim.plan.noise`: the sensors and noise a plan assumes (:class:`PlanNoise`);
- :mod:`sim.plan.motion`: the motion geometry (segments, chords, open runs);
- :mod:`sim.plan.bound`: the bound of planned runs and the :class:`Plan` it predicts;
- :mod:`sim.plan.search`: the search for a plan and its lengthening to a target std.
"""

from __future__ import annotations

from sim.plan.bound import (
    MAX_NATURAL_STD,
    Plan,
    check_determined,
    ends_only,
    fixes_bound,
    gyro_comparison,
    is_model_parameter,
    model_block,
    noise_free_run,
    objective,
    plan_bound,
    report_std,
)
from sim.plan.limits import (
    BYTES_PER_MOCAP_SAMPLE,
    BYTES_PER_PLANNED_S,
    BYTES_PER_SENSOR_SAMPLE,
    DEFAULT_EXTENT_M,
    MAX_EVALS,
    MAX_RUNS,
    PLAN_RANGES,
    REFERENCES,
    MotionPeaks,
    PlanLimits,
    check_plan_size,
    check_range,
    check_reference,
    limits_of,
    motion_peaks,
    omr4_drive_limits,
    plan_memory,
    positive_duration,
    robot_limits,
)
from sim.plan.motion import (
    PlannedRun,
    line_waypoints,
    max_turn_per_m,
    open_line_runs,
    pattern_waypoints,
    segment_speed,
)
from sim.plan.noise import (
    PlanNoise,
    check_gyro,
)
from sim.plan.search import (
    baseline_bound,
    plan_fixes,
    plan_for_target,
    plan_mocap,
    repeat_runs,
    replan_duration,
    target_factor,
)

__all__ = [
    "BYTES_PER_MOCAP_SAMPLE",
    "BYTES_PER_PLANNED_S",
    "BYTES_PER_SENSOR_SAMPLE",
    "DEFAULT_EXTENT_M",
    "MAX_EVALS",
    "MAX_NATURAL_STD",
    "MAX_RUNS",
    "PLAN_RANGES",
    "REFERENCES",
    "MotionPeaks",
    "Plan",
    "PlanLimits",
    "PlanNoise",
    "PlannedRun",
    "baseline_bound",
    "check_determined",
    "check_gyro",
    "check_plan_size",
    "check_range",
    "check_reference",
    "ends_only",
    "fixes_bound",
    "gyro_comparison",
    "is_model_parameter",
    "limits_of",
    "line_waypoints",
    "max_turn_per_m",
    "model_block",
    "motion_peaks",
    "noise_free_run",
    "objective",
    "omr4_drive_limits",
    "open_line_runs",
    "pattern_waypoints",
    "plan_bound",
    "plan_fixes",
    "plan_for_target",
    "plan_memory",
    "plan_mocap",
    "positive_duration",
    "repeat_runs",
    "replan_duration",
    "report_std",
    "robot_limits",
    "segment_speed",
    "target_factor",
]
