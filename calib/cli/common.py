"""What the subcommands share: log and estimation arguments, robot loading, JSON, progress.

Every subcommand module imports its shared pieces from here and never from another subcommand
(as evo's ``main_ape`` and ``main_rpe`` share ``common_ape_rpe``):

- :func:`add_log_arguments` / :func:`add_read_options` and :func:`log_read_options`: the LOG
  paths and the reader options (robot, topics, counter width, ground truth);
- :func:`robot_argument`, :func:`robot_for_log` and :func:`load_logs`: the robot of ``--robot``
  or of an OptiOdom session's metadata, and the runs of the logs;
- :func:`add_estimation_arguments` and :func:`estimation_options`: the parameter model, back
  end, noise model and robust loss of the estimators;
- the option types :func:`positive_int`, :func:`nonnegative_int`, :func:`positive_float`,
  :func:`nonnegative_float` and :func:`finite_float` (each for one flag), and
  :func:`noise_level` (a noise level, by the calibration file's rule): a bad value is bad
  input (exit 2, one line naming the flag) before any work;
- :func:`command_inputs`, :func:`check_outputs` and :func:`guarded_outputs`: what a command
  reads, and the :class:`calib._files.Outputs` transaction that writes all of its outputs or
  none and never over an input; :func:`check_memory` (of :mod:`calib.budget`, where the
  capabilities check the sizes a user sets) for commands whose size the user sets;
- :func:`emit_json` and :class:`Progress`.

Building the parser loads no log reader and no estimator (``omnical --help`` starts fast): this
module imports :mod:`calib.io` and :mod:`calib.estimate` inside the functions that use them, and
the options whose defaults the estimators define (:func:`add_estimation_arguments`) take them
through :func:`deferred_argument`, which asks for them only when that subcommand is parsed or its
help is shown.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

from calib._files import Outputs
from calib._json import to_json_types
from calib._typing import ESTIMATOR_CHOICES, LOSS_NAMES, MODEL_CHOICES, PathLike
from calib.budget import available_memory as available_memory
from calib.budget import check_memory as check_memory
from calib.errors import InputError
from calib.robot import Robot, load_robot, noise_level_problem
from calib.runlog import RunLog

if TYPE_CHECKING:
    from calib.estimate import EstimationOptions

#: Help of the LOG arguments of the commands that read logs.
LOGS_HELP = ("logs: .mcap, rosbag2 folder, a folder of bags (.mcap/.db3 files, rosbag2 "
             "folders), CSV folder, OptiOdom session or run file (OptiOdom logs take their "
             "robot from the metadata without --robot)")


# ---------------------------------------------------------------------- option types
def _option_type(flag: str, kind: type, ok: Callable[[Any], bool], rule: str,
                 at_most: float | None = None) -> Callable[[str], Any]:
    """An argparse ``type`` for ``flag``: ``kind(text)`` that passes ``ok`` (and is at most
    ``at_most`` in magnitude), else InputError.

    The error is ours, not argparse's: it leaves ``parse_args`` and :func:`calib.cli.main.main`
    prints it as one line with exit code 2, like every other bad input.
    """
    if at_most is not None:
        rule += f", at most {at_most:g}" + (" in magnitude" if rule.startswith("a finite") else "")

    def convert(text: str) -> Any:
        try:
            value = kind(text) + kind(0)  # + 0: -0.0 is 0.0
        except (TypeError, ValueError):
            value = None
        if value is None or (kind is float and not math.isfinite(value)) or not ok(value) or (
                at_most is not None and abs(value) > at_most):
            raise InputError(f"{flag} must be {rule}, got {text!r}")
        return value

    convert.__name__ = f"{kind.__name__}_for_{flag.lstrip('-').replace('-', '_')}"
    return convert


def positive_int(flag: str, at_most: float | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for ``flag``: an integer >= 1 (else InputError naming the flag)."""
    return _option_type(flag, int, lambda v: v >= 1, "a positive integer", at_most)


def nonnegative_int(flag: str, at_most: float | None = None) -> Callable[[str], int]:
    """An argparse ``type`` for ``flag``: an integer >= 0."""
    return _option_type(flag, int, lambda v: v >= 0, "an integer >= 0", at_most)


def finite_float(flag: str, at_most: float | None = None) -> Callable[[str], float]:
    """An argparse ``type`` for ``flag``: a finite number (no NaN, no infinity)."""
    return _option_type(flag, float, lambda v: True, "a finite number", at_most)


def positive_float(flag: str, at_most: float | None = None,
                   at_least: float = 0.0) -> Callable[[str], float]:
    """An argparse ``type`` for ``flag``: a finite number > 0 (and >= ``at_least``)."""
    rule = "positive (a finite number > 0)" if not at_least else f"at least {at_least:g}"
    return _option_type(flag, float, lambda v: v > 0 and v >= at_least, rule, at_most)


def nonnegative_float(flag: str, at_most: float | None = None) -> Callable[[str], float]:
    """An argparse ``type`` for ``flag``: a finite number >= 0."""
    return _option_type(flag, float, lambda v: v >= 0, "a finite number >= 0", at_most)


def deferred_type(flag: str, make: Callable[[], Callable[[str], Any]]) -> Callable[[str], Any]:
    """An argparse ``type`` for ``flag`` that ``make()`` builds when a value is first converted:
    for a bound that lives in a heavy module (it loads only when the flag is given)."""
    built: list[Callable[[str], Any]] = []

    def convert(text: str) -> Any:
        if not built:
            built.append(make())
        return built[0](text)

    convert.__name__ = f"deferred_for_{flag.lstrip('-').replace('-', '_')}"
    return convert


def topic_name(flag: str) -> Callable[[str], str]:
    """An argparse ``type`` for a topic flag: a non-empty name without blanks (an empty one
    would silently mean the default topic)."""
    def convert(text: str) -> str:
        if not text.strip() or any(c.isspace() for c in text):
            raise InputError(f"{flag} must be a topic name such as /imu, got {text!r}")
        return text

    convert.__name__ = f"topic_for_{flag.lstrip('-').replace('-', '_')}"
    return convert


def noise_level(flag: str, key: str, *, positive: bool = False) -> Callable[[str], float]:
    """An argparse ``type`` for ``flag``, a noise level: the calibration file's rule for
    ``noise.<key>`` (:func:`calib.robot.noise_level_problem`), and > 0 with ``positive``."""

    def convert(text: str) -> float:
        try:
            value = float(text) + 0.0
        except ValueError:
            value = math.nan
        problem = noise_level_problem(key, value)
        if positive and (value == 0 or not math.isfinite(value) or value < 0):
            problem = "must be positive (a finite number > 0)"
        if problem:
            raise InputError(f"{flag} {problem}, got {text!r}")
        return value

    convert.__name__ = f"noise_level_for_{flag.lstrip('-').replace('-', '_')}"
    return convert


# ---------------------------------------------------------------------- deferred defaults
class DefaultFloat(float):
    """A default of :func:`deferred_argument`, told apart from the same number given on the
    command line (those come through the option's ``type``, as plain floats)."""

    __slots__ = ()


_UNSET: Any = object()


class _Deferred(argparse.Action):
    """A ``store`` action whose default and help come from ``resolve()`` when first needed.

    argparse reads an action's ``default`` when the parser that holds it parses, and its
    ``help`` when that parser formats its help: neither happens for the other subcommands, so
    ``resolve`` (which may import an estimator) runs only for the subcommand that needs it.
    """

    _override: Any = _UNSET

    def __init__(self, option_strings: Sequence[str], dest: str, *,
                 resolve: Callable[[], Any], help_template: str = "",
                 help_values: Callable[[], Mapping[str, Any]] | None = None,
                 is_default: bool = True, **kwargs: Any) -> None:
        self._resolve = resolve
        self._template = help_template
        self._values = help_values
        self._is_default = is_default
        super().__init__(option_strings, dest, **kwargs)

    @property  # type: ignore[override]
    def default(self) -> Any:
        if self._override is not _UNSET or not self._is_default:
            return None if self._override is _UNSET else self._override
        value = self._resolve()
        return DefaultFloat(value) if isinstance(value, float) else value

    @default.setter
    def default(self, value: Any) -> None:
        self._override = _UNSET if value is None else value

    @property  # type: ignore[override]
    def help(self) -> str:
        values = dict(self._values() if self._values is not None else {})
        return self._template.format(default=self._resolve(), **values).replace("%", "%%")

    @help.setter
    def help(self, value: str | None) -> None:
        pass  # the help is the template's

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace,
                 values: Any, option_string: str | None = None) -> None:
        setattr(namespace, self.dest, values)


def deferred_argument(p: argparse.ArgumentParser | argparse._ArgumentGroup, *flags: str,
                      resolve: Callable[[], Any], help: str, is_default: bool = True,
                      help_values: Callable[[], Mapping[str, Any]] | None = None,
                      **kwargs: Any) -> None:
    """Add an option whose default (and the ``{default}`` in its ``help``) is ``resolve()``,
    called only when the subcommand is parsed or its help shown (see :class:`_Deferred`).

    Parameters
    ----------
    p : ArgumentParser or argument group
    *flags : str
        The option strings.
    resolve : callable
        Returns the default; cache it if it is costly (it may be called more than once). A
        float default is a :class:`DefaultFloat` (:func:`is_default`).
    help : str
        Help text, a ``str.format`` template with ``{default}`` and the keys of
        ``help_values()``.
    is_default : bool
        False: ``resolve()`` only fills the help (the value a command uses when the option is
        not given), the option's default stays None.
    help_values : callable, optional
        More values for the help template.
    **kwargs
        Passed to ``add_argument`` (``type``, ``choices``, ``metavar``...).
    """
    p.add_argument(*flags, action=_Deferred, resolve=resolve, help_template=help,
                   help_values=help_values, is_default=is_default, **kwargs)


def is_default(value: Any) -> bool:
    """Whether an option's value is the default of a :func:`deferred_argument`."""
    return isinstance(value, DefaultFloat)


@cache
def estimation_defaults() -> dict[str, Any]:
    """The defaults of :class:`calib.estimate.EstimationOptions`, its
    :class:`calib.estimate.SolverParams` and :class:`calib.estimate.NoiseModel` that the
    estimation options show: ``window_s``, ``mocap_sigma_mm``, ``mocap_sigma_deg``, ``slip``,
    ``slip_tau_ms``, ``loss``, ``max_iterations``, ``gyro_noise`` (rad/s), ``gyro_step`` (s),
    ``wheel_walk``."""
    from calib.estimate import EstimationOptions, NoiseModel

    opts, noise = EstimationOptions(), NoiseModel()
    return {"window_s": opts.window_s, "mocap_sigma_mm": noise.sigma_pos_m * 1e3,
            "mocap_sigma_deg": noise.sigma_yaw_deg, "slip": noise.slip_sigma,
            "slip_tau_ms": noise.slip_tau_s * 1e3, "loss": opts.loss,
            "max_iterations": opts.solver.max_iterations,
            "gyro_noise": noise.gyro_sigma_radps, "gyro_step": opts.gyro_step_s,
            "wheel_walk": noise.wheel_walk}


def _estimation_default(name: str) -> Callable[[], Any]:
    return lambda: estimation_defaults()[name]


# ---------------------------------------------------------------------- logs and robots
def add_read_options(p: argparse.ArgumentParser, *, robot: bool = True) -> None:
    """The reader options every command that reads logs shares (robot, topics, counters);
    ``robot=False`` leaves out ``--robot`` (a command that makes the robot file)."""
    if robot:
        p.add_argument("--robot", metavar="R",
                       help="robot or calibration YAML, or a preset (omr4, optiodom-omni3)")
    p.add_argument("--joints-topic", metavar="TOPIC", type=topic_name("--joints-topic"),
                   help="JointState topic (/joint_states)")
    p.add_argument("--pose-topic", metavar="TOPIC", type=topic_name("--pose-topic"),
                   help="ground-truth topic (/mocap/pose): PoseStamped, PoseWithCovarianceStamped, "
                        "TransformStamped, Odometry, or TFMessage (/tf, see --pose-frame)")
    p.add_argument("--pose-frame", metavar="PARENT:CHILD",
                   help="the ground-truth transform of a /tf pose topic (default: the one child "
                        "frame that moves)")
    p.add_argument("--imu-topic", metavar="TOPIC", type=topic_name("--imu-topic"),
                   help="Imu topic (/imu)")
    p.add_argument("--counter-bits", type=int, choices=(16, 32),
                   help="unwrap CSV tick counters of this width")
    p.add_argument("--ground-truth", metavar="TUM",
                   help="TUM ground truth of a CSV log or a bag (replacing the bag's own), on "
                        "the log's clock")


def add_log_arguments(p: argparse.ArgumentParser, logs_help: str = LOGS_HELP) -> None:
    """The ``LOG...`` positional arguments followed by :func:`add_read_options`."""
    p.add_argument("logs", nargs="+", metavar="LOG", help=logs_help)
    add_read_options(p)


def log_read_options(args: argparse.Namespace) -> dict[str, Any]:
    """Keyword arguments of :func:`calib.io.read_logs` from the options of
    :func:`add_read_options` (everything but the robot)."""
    topics = {k: v for k, v in (("joints", args.joints_topic), ("pose", args.pose_topic),
                                ("imu", args.imu_topic)) if v}
    return {"topics": topics or None, "counter_bits": args.counter_bits,
            "ground_truth": args.ground_truth, "pose_frame": args.pose_frame}


def robot_argument(args: argparse.Namespace) -> Robot | None:
    """The robot named by ``--robot``, if any."""
    return load_robot(args.robot) if args.robot else None


def robot_for_log(args: argparse.Namespace, first_log: PathLike) -> Robot | None:
    """``--robot``, else the robot an OptiOdom log's metadata implies, else None."""
    from calib.io import detect_format, read_optiodom_robot
    from calib.io.detect import expand_logs

    robot = robot_argument(args)
    first = expand_logs(first_log)[0]
    if robot is None and detect_format(first) == "optiodom":
        robot = read_optiodom_robot(first)
    return robot


def load_logs(args: argparse.Namespace) -> tuple[Robot, list[RunLog]]:
    """The robot (:func:`robot_for_log` of the first LOG) and every run of ``args.logs``, with
    ground-truth stamps within 1 us of an encoder stamp merged into it (``merge_stamps``).

    Raises
    ------
    InputError
        If neither ``--robot`` nor OptiOdom metadata gives a robot.
    """
    from calib.io import read_logs

    robot = robot_for_log(args, args.logs[0])
    if robot is None:
        raise InputError("--robot is required for logs other than OptiOdom sessions")
    return robot, read_logs(args.logs, robot, merge_stamps=True, **log_read_options(args))


# ---------------------------------------------------------------------- estimation
def add_estimation_arguments(p: argparse.ArgumentParser) -> None:
    """Parameter model, back end, noise model and robust loss (:func:`estimation_options`).

    The defaults are those of :class:`calib.estimate.EstimationOptions`, its
    :class:`calib.estimate.SolverParams` and :class:`calib.estimate.NoiseModel`.
    """
    p.add_argument("--model", choices=MODEL_CHOICES, default="auto",
                   help="auto (default): per-wheel when a Wald test on the per-wheel fit says "
                        "the wheels differ, else shared; shared: 3 skews, one r, one L; "
                        "per-wheel: skew, r, L per wheel")
    p.add_argument("--estimator", choices=ESTIMATOR_CHOICES, default="auto",
                   help="auto (default): graph, or windowed when the graph fit's errors are "
                        "correlated in time beyond its noise model; graph (GTSAM factor "
                        "graph), lsq (scipy least squares, same objective) or windowed (mocap "
                        "windows of --window-s, robust on real robots)")
    deferred_argument(p, "--window-s", type=positive_float("--window-s", 1e6),
                      resolve=_estimation_default("window_s"),
                      help="window length of the windowed estimator (s), default {default:g}")
    marker = p.add_mutually_exclusive_group()
    marker.add_argument("--marker-offset", action="store_true", default=None,
                        help="estimate the mocap marker position in the base frame (default "
                             "with the shared model when the ground truth is mocap; the "
                             "per-wheel model's arms absorb it)")
    marker.add_argument("--no-marker-offset", dest="marker_offset", action="store_false",
                        help="take the mocap body as the base frame")
    p.add_argument("--clock-offset", action="store_true",
                   help="also estimate a clock offset per run between encoders and mocap")
    # These land in the calibration's noise section: they obey its bounds.
    deferred_argument(p, "--mocap-sigma-mm",
                      type=noise_level("--mocap-sigma-mm", "mocap_sigma_mm", positive=True),
                      resolve=_estimation_default("mocap_sigma_mm"),
                      help="mocap position noise std (mm), default {default:g}")
    deferred_argument(p, "--mocap-sigma-deg",
                      type=noise_level("--mocap-sigma-deg", "mocap_sigma_deg", positive=True),
                      resolve=_estimation_default("mocap_sigma_deg"),
                      help="mocap yaw noise std (deg), default {default:g}")
    deferred_argument(p, "--slip", type=noise_level("--slip", "slip", positive=True),
                      resolve=_estimation_default("slip"), help_values=estimation_defaults,
                      help="relative white wheel slip per {slip_tau_ms:g} ms (std), default "
                           "{default:g}")
    deferred_argument(p, "--wheel-walk", type=noise_level("--wheel-walk", "wheel_walk"),
                      resolve=_estimation_default("wheel_walk"), metavar="RAD_PER_SQRT_S",
                      help="additive wheel-angle random walk (std per sqrt(s)), default "
                           "{default:g}; any noise flag fixes the levels instead of estimating "
                           "them")
    deferred_argument(p, "--loss", choices=LOSS_NAMES, resolve=_estimation_default("loss"),
                      help="robust loss: cauchy (Huber first, then Cauchy) or huber; default "
                           "{default}")
    deferred_argument(p, "--max-iterations", type=positive_int("--max-iterations", 10**6),
                      resolve=_estimation_default("max_iterations"),
                      help="iteration limit of the optimiser (default {default:d})")


def estimation_options(args: argparse.Namespace) -> EstimationOptions:
    """The options of :func:`add_estimation_arguments`, checked.

    ``--model shared`` also compares with the per-wheel fit (``compare_models``). The marker
    offset is as given; without ``--marker-offset`` / ``--no-marker-offset``
    (``args.marker_offset is None``) it is off here, and a command that reads the logs decides
    with :func:`marker_default`.

    Raises
    ------
    InputError
        If a noise standard deviation is not in (0, 1000), or an option the estimator
        rejects (window length, iteration limit).
    """
    from calib.estimate import EstimationOptions, NoiseModel, SolverParams

    for name in ("mocap_sigma_mm", "mocap_sigma_deg", "slip"):
        v = getattr(args, name)
        if not (v > 0 and v < 1e3):
            raise InputError(f"--{name.replace('_', '-')} must be positive, got {v}")
    return EstimationOptions(
        model=args.model, marker_offset=bool(args.marker_offset), clock_offset=args.clock_offset,
        compare_models=args.model == "shared",
        noise=NoiseModel(args.mocap_sigma_mm * 1e-3, args.mocap_sigma_deg, args.slip,
                         wheel_walk=float(getattr(args, "wheel_walk", 0.0))),
        window_s=args.window_s, loss=args.loss,
        solver=SolverParams(max_iterations=args.max_iterations),
    )


def marker_default(args: argparse.Namespace, runs: Sequence[RunLog]) -> bool:
    """Whether to estimate the marker offset: the flag if given, else on for mocap.

    Without ``--marker-offset`` / ``--no-marker-offset``: on when every run's ground truth is
    dense mocap (:func:`calib.estimate.api.dense_ground_truth`) and the model is not forced
    per-wheel (its arms take a marker shift; ``auto`` fits the marker with the shared model
    only). Off for pose fixes.
    """
    from calib.estimate.api import dense_ground_truth

    if args.marker_offset is not None:
        return bool(args.marker_offset)
    return args.model != "per-wheel" and dense_ground_truth(runs)


# ---------------------------------------------------------------------- output
def command_inputs(logs: Iterable[PathLike] = (), files: Iterable[PathLike | None] = ()
                   ) -> tuple[list[Path], list[Path]]:
    """Every file and log folder a command reads: what its outputs must never land on.

    Parameters
    ----------
    logs : iterable of path-like
        Log paths (:func:`calib.io.detect.log_footprint` adds the files read beside them).
    files : iterable of path-like or None
        Other inputs (robot or calibration file, ground truth, waypoints); None, a preset name
        and anything else that does not exist are skipped.

    Returns
    -------
    files, folders : list of Path
    """
    from calib.io.detect import log_footprint

    out_files: list[Path] = []
    folders: list[Path] = []
    for log in logs:
        f, d = log_footprint(log)
        out_files += f
        folders += d
    out_files += [Path(f) for f in files if f is not None and Path(f).exists()]
    return out_files, folders


def guarded_outputs(inputs: tuple[Sequence[PathLike], Sequence[PathLike]]) -> Outputs:
    """The output transaction of a command that reads ``inputs`` (:func:`command_inputs`).

    Use it as ``with guarded_outputs(inputs) as out:``, declare every output first
    (``out.file(path)``, ``out.folder(path)``: each is checked before the work starts), write to
    the staged paths they return; leaving the block renames them all into place, an exception
    or Ctrl-C leaves everything as it was.
    """
    files, folders = inputs
    return Outputs(protect_files=files, protect_folders=folders)


def check_outputs(inputs: tuple[Sequence[PathLike], Sequence[PathLike]],
                  outputs: Iterable[tuple[PathLike, str]]) -> None:
    """Check output paths against a command's inputs before any work, staging nothing.

    Parameters
    ----------
    inputs : (files, folders)
        :func:`command_inputs`.
    outputs : iterable of (path-like, kind)
        Each output and ``"file"`` or ``"folder"``.

    Raises
    ------
    InputError
        If an output is an input or inside an input log folder, or its folder is missing or
        read-only, or it is a folder where a file is expected (or the other way round).
    """
    guard = guarded_outputs(inputs)
    for path, kind in outputs:
        guard.check(path, kind)


def emit_json(obj: Any) -> None:
    """Print ``obj`` as strict JSON on stdout (NaN and infinities as null).

    Raises
    ------
    TypeError
        If ``obj`` holds a value :func:`calib._json.to_json_types` does not know.
    """
    text = json.dumps(to_json_types(obj, nonfinite="null"), indent=2, allow_nan=False)
    sys.stdout.write(text + "\n")


class Progress:
    """Progress lines on stderr, unless ``quiet``."""

    def __init__(self, quiet: bool = False) -> None:
        self.quiet = quiet

    def log(self, message: str) -> None:
        """One line on stderr."""
        if not self.quiet:
            sys.stderr.write(f"{message}\n")
