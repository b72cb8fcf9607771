"""Plausibility of a run's data: unit mistakes are named before anything is fitted.

A log whose ground-truth positions are in millimetres, whose headings are in degrees, whose
wheel angles are in degrees (or whose tick columns hold angles), or whose times are in
milliseconds is read without complaint by every format reader, and an estimator then fits it:
a radius of 40 m, or of 0.7 mm. The checks here compare what the data says with what the
nominal robot implies, and raise an :class:`~calib.errors.OmnicalError` naming the likely unit.

- :func:`motion_ratios`: how far the ground truth moves and turns compared with the wheels of
  the nominal robot (ticks -> wheel angles -> body motion through the kinematics), as medians of
  ratios over windows of two seconds in which the wheels moved (robust to pauses, noise, a
  mocap marker that is not at the wheel centre and the skew errors of the nominal robot).
- :func:`check_time_units`: encoder (or ground-truth) stamps at a rate no robot logs at.
- :func:`check_motion_units`: the ratios far outside :data:`PLAUSIBLE_RATIO`.
- :func:`check_wheel_directions`: the robot's drive directions and encoder signs against the
  ticks and the ground truth (:func:`calib.robot_init.wheel_fixes`), every wrong wheel in one
  message.
- :func:`check_run`, :func:`findings`: all three, raising the first problem or listing them.
- :func:`data_notes`: what is worth saying but not refusing (joint positions off whole ticks).
- :func:`find_gaps`, :func:`split_at_gaps`: a dropout of the ground truth (or of the encoders)
  much longer than the sampling interval splits a run into parts ``NAME#1``, ``NAME#2``...

:func:`calib.io.read_logs` applies them to every run it reads, so every command sees them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from calib import kinematics
from calib._typing import Array, IntArray
from calib.errors import LogError, LogFormatError, OmnicalError, RobotMismatchError, TimestampError
from calib.robot import Robot
from calib.robot_init import wheel_fixes
from calib.runlog import RunLog

__all__ = [
    "GAP_FACTOR",
    "GAP_MIN_S",
    "MIN_PART_S",
    "PLAUSIBLE_RATIO",
    "DataWarning",
    "Gap",
    "MotionRatios",
    "check_motion_units",
    "check_run",
    "check_time_units",
    "check_wheel_directions",
    "data_notes",
    "find_gaps",
    "findings",
    "motion_ratios",
    "split_at_gaps",
]

#: The ground truth may move (or turn) between 1/3 and 3 times as far as the nominal robot's
#: wheels imply: real robots differ from their nominal values by a few per cent, a mocap marker
#: away from the centre adds a little; a unit mistake is a factor of 57, 100 or 1000.
PLAUSIBLE_RATIO = 3.0
#: Between sparse poses (measured by hand) the band is this wide instead.
SPARSE_RATIO = 10.0
#: Fewer usable windows than this (a log of a few seconds) are not judged.
MIN_WINDOWS = 3
#: Length of the comparison windows (s).
WINDOW_S = 2.0
#: Grid step (s) on which a dense ground truth's path and turn are summed (coarse enough that
#: mocap noise adds little to them).
SUB_STEP_S = 0.2
#: A window counts as moving when the wheels' path in it is at least this (m) and this share of
#: the 90th percentile of the moving windows (sparse poses: the chord, and at least half the
#: path, so no back and forth).
MIN_PATH_M = 2e-3
MOVING_SHARE = 0.2
#: A window counts as turning when the wheels turn at least this (rad) and this share of the
#: 90th percentile (sparse poses: one way, and at most :data:`MAX_TURN_RAD`, beyond which
#: headings measured far apart are ambiguous by whole turns).
MIN_TURN_RAD = 0.05
MAX_TURN_RAD = 2.5
#: Positions are compared where the wheels' path is at least this share of the rim travel of
#: their rotation (arm x turn), headings where that rim travel is at least this share of the
#: path: elsewhere a marker off the centre (up to about half the arm) or a few degrees of skew
#: would fake motion.
TRANSLATION_SHARE = 0.5
ROTATION_SHARE = 0.25
#: Slowest plausible stream rate (Hz): a median interval longer than 1/MIN_RATE_HZ is a time
#: unit mistake when the wheels also move implausibly slowly (below :data:`SLOW_WHEELS_M_S` at
#: the 90th percentile of one-second windows).
MIN_RATE_HZ = 2.0
SLOW_WHEELS_M_S = 0.02
#: A stream needs this many samples before its rate is judged.
MIN_RATE_SAMPLES = 20
#: A gap is an interval longer than ``max(GAP_MIN_S, GAP_FACTOR x median interval)``.
GAP_MIN_S = 0.5
GAP_FACTOR = 20.0
#: Ground truth counts as a dense stream (which may have gaps) at this rate or faster, with at
#: least :data:`MIN_RATE_SAMPLES` samples; sparse poses measured by hand have no gaps.
DENSE_GT_MAX_INTERVAL_S = 0.5
#: Parts of a split run shorter than this (s of ground truth) are dropped.
MIN_PART_S = 2.0
MIN_PART_SAMPLES = 10

#: Units a ratio may reveal, ``(factor, name)``; a ratio within 25 % of a factor names it.
POSITION_UNITS = ((1000.0, "millimetres"), (100.0, "centimetres"), (1000.0 / 25.4, "inches"),
                  (1.0 / 0.3048, "feet"), (0.001, "kilometres"))
TIME_UNITS = ((1e3, "milliseconds"), (1e6, "microseconds"), (1e9, "nanoseconds"))
UNIT_TOLERANCE = 1.25


class DataWarning(UserWarning):
    """Something about a run's data a user should know, that is not an error (a gap that split
    the run, a part too short to keep); the command line prints it on stderr."""


@dataclass(frozen=True)
class MotionRatios:
    """How the ground truth moves compared with the nominal robot's wheels.

    Attributes
    ----------
    position : float
        Median over moving windows of (ground-truth path) / (wheels' path), or of chords
        between sparse poses; NaN without any such window.
    heading : float
        Median over turning windows of (ground-truth turn) / (wheels' turn); NaN without any.
    n_position, n_heading : int
        Number of windows behind each median.
    dense : bool
        Whether the ground truth was dense (windows of seconds), not sparse poses (pairs).
    """

    position: float
    heading: float
    n_position: int
    n_heading: int
    dense: bool = True


@dataclass(frozen=True)
class Gap:
    """A dropout of one stream: ``stream`` (``ground truth`` or ``encoders``), its start (s)
    and its length (s)."""

    stream: str
    start_s: float
    length_s: float

    def __str__(self) -> str:
        return f"a {self.length_s:.3g} s gap in the {self.stream} at {self.start_s:.3f} s"


# ---------------------------------------------------------------------- motion
def motion_ratios(run: RunLog, robot: Robot, window_s: float = WINDOW_S) -> MotionRatios:
    """Median ratios of ground-truth motion to the motion the nominal robot's wheels imply.

    The wheels are dead-reckoned with ``robot`` (its ticks_per_rev, encoder signs and wheel
    matrix) over the overlap of the streams. A dense ground truth (poses at least every
    :data:`DENSE_GT_MAX_INTERVAL_S`) is compared in windows of ``window_s``: the path length of
    the poses taken every :data:`SUB_STEP_S` against the wheels' path (invariant to any heading
    error of the nominal robot), and the total turn of both on that grid. Sparse poses (measured
    by hand) are compared pair by pair: chords where the wheels went mostly straight, heading
    changes where they turned one way by less than :data:`MAX_TURN_RAD`.

    Parameters
    ----------
    run : RunLog
        Wheels in the robot's order.
    robot : Robot
    window_s : float
        Window length in s (dense ground truth).

    Returns
    -------
    MotionRatios
    """
    nan = MotionRatios(math.nan, math.nan, 0, 0)
    lo, hi = run.overlap()
    if not math.isfinite(lo) or run.enc_t.size < 2:
        return nan
    inside = (run.gt_t >= lo) & (run.gt_t <= hi)
    tg, pg = run.gt_t[inside], run.gt_pose[inside]
    if tg.size < 2:
        return nan
    dr = kinematics.dead_reckon(robot.wheel_matrix(), run.tick_increments(),
                                float(robot.ticks_per_rev), robot.encoder_sign,
                                continuous_heading=True)
    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(dr[:, :2], axis=0).T))])
    turn = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(dr[:, 2])))])
    dense = _median_interval(tg) <= DENSE_GT_MAX_INTERVAL_S
    # Poses on a grid of SUB_STEP_S (dense) or every pose (sparse); windows of grid steps.
    step = SUB_STEP_S if dense else 0.0
    idx = _grid(tg, step)
    tg, pg = tg[idx], pg[idx]
    w = {k: np.interp(tg, run.enc_t, col) for k, col in
         (("x", dr[:, 0]), ("y", dr[:, 1]), ("th", dr[:, 2]), ("path", path), ("turn", turn))}
    edges = _grid(tg, window_s) if dense else np.arange(tg.size)
    if edges.size < 2:
        return nan
    a, b = edges[:-1], edges[1:]
    path_w = w["path"][b] - w["path"][a]
    arc_w = w["turn"][b] - w["turn"][a]
    if dense:
        seg_g = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pg[:, :2], axis=0).T))])
        arc_g_cum = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(pg[:, 2])))])
        arc_s = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(w["th"])))])
        dist_g, dist_w = seg_g[b] - seg_g[a], path_w
        turn_g, turn_w = arc_g_cum[b] - arc_g_cum[a], arc_s[b] - arc_s[a]
        moving = dist_w >= MIN_PATH_M
        turning = turn_w >= MIN_TURN_RAD
    else:
        dist_g = np.hypot(pg[b, 0] - pg[a, 0], pg[b, 1] - pg[a, 1])
        dist_w = np.hypot(w["x"][b] - w["x"][a], w["y"][b] - w["y"][a])
        turn_g, turn_w = np.abs(pg[b, 2] - pg[a, 2]), np.abs(w["th"][b] - w["th"][a])
        moving = (dist_w >= MIN_PATH_M) & (dist_w >= 0.5 * path_w)
        turning = (turn_w >= MIN_TURN_RAD) & (turn_w <= MAX_TURN_RAD) & (turn_w >= 0.5 * arc_w)
    # Translation that a marker off the centre could fake (rotation-dominated windows) and
    # rotation that a skew error of the nominal robot could fake (translation-dominated ones)
    # are left out of the position and the heading comparison.
    arm = float(np.mean(robot.arm))
    moving &= path_w >= TRANSLATION_SHARE * arm * arc_w
    turning &= arm * arc_w >= ROTATION_SHARE * path_w
    if moving.any():
        moving &= dist_w >= MOVING_SHARE * np.quantile(dist_w[moving], 0.9)
    if turning.any():
        turning &= turn_w >= MOVING_SHARE * np.quantile(turn_w[turning], 0.9)
    pos = float(np.median(dist_g[moving] / dist_w[moving])) if moving.any() else math.nan
    head = float(np.median(turn_g[turning] / turn_w[turning])) if turning.any() else math.nan
    return MotionRatios(pos, head, int(moving.sum()), int(turning.sum()), bool(dense))


def _grid(t: Array, step: float) -> IntArray:
    """Indices into stamps ``t``: the first at or after each multiple of ``step`` from
    ``t[0]``, and the last (every index for ``step = 0``)."""
    if step <= 0 or (t[-1] - t[0]) / step >= t.size:
        return np.arange(t.size, dtype=np.int64)
    marks = t[0] + step * np.arange(int((t[-1] - t[0]) // step) + 1)
    idx = np.unique(np.append(np.searchsorted(t, marks), t.size - 1))
    return idx[idx < t.size].astype(np.int64)


def _outside(ratio: float, n: int, band: float) -> bool:
    return n >= MIN_WINDOWS and math.isfinite(ratio) and not (1.0 / band <= ratio <= band)


def _log_distance(a: float, b: float) -> float:
    """``|log(a / b)|``, infinite unless both are positive and finite."""
    if not (a > 0 and b > 0 and math.isfinite(a) and math.isfinite(b)):
        return math.inf
    return abs(math.log(a / b))


def _unit(ratio: float, units: tuple[tuple[float, str], ...]) -> str | None:
    for factor, name in units:
        if _near(ratio, factor):
            return name
    return None


def _near(ratio: float, factor: float) -> bool:
    return _log_distance(ratio, factor) < math.log(UNIT_TOLERANCE)


def check_motion_units(run: RunLog, robot: Robot, ratios: MotionRatios | None = None) -> None:
    """The ground truth moves and turns about as far as the robot's wheels imply.

    Parameters
    ----------
    run : RunLog
        Fitted to ``robot`` (wheels in its order).
    robot : Robot
    ratios : MotionRatios, optional
        Precomputed :func:`motion_ratios`.

    Raises
    ------
    RobotMismatchError
        If positions and headings are off by the same factor (the wheels are off): joint
        angles in degrees, tick columns holding wheel angles, or a ticks_per_rev or radius
        that is not the log's.
    LogFormatError
        If only the positions are off (millimetres, centimetres, ...) or only the headings,
        by the factor of degrees. Headings off by another factor are left to the estimators,
        which name the wheel whose encoder_sign or beta_deg is wrong.
    """
    m = motion_ratios(run, robot) if ratios is None else ratios
    band = PLAUSIBLE_RATIO if m.dense else SPARSE_RATIO
    pos_bad = _outside(m.position, m.n_position, band)
    head_bad = _outside(m.heading, m.n_heading, band)
    if not (pos_bad or head_bad):
        return
    src = run.source
    if pos_bad and m.position == 0.0:
        raise LogFormatError(f"{src}: the ground truth stands still where the wheels of robot "
                             f"{robot.name!r} move ({m.n_position} windows); is it this "
                             "robot's pose stream?")
    moves = (f"move {m.position:.4g}x as far as the wheels of robot {robot.name!r} imply "
             f"(median over {m.n_position} windows)")
    turns = (f"turn {m.heading:.4g}x as far as the wheels of robot {robot.name!r} imply "
             f"(median over {m.n_heading} windows)")
    pos_unit = _unit(m.position, POSITION_UNITS) if pos_bad else None
    wheels = (pos_bad and head_bad and _log_distance(m.position, m.heading) < math.log(2.0)) \
        or (pos_bad and not math.isfinite(m.heading) and pos_unit is None)
    if wheels:
        what = f"the ground-truth positions {moves}"
        if head_bad:
            what = (f"the ground truth moves {m.position:.4g}x and turns {m.heading:.4g}x as far "
                    f"as the wheels of robot {robot.name!r} imply (medians over {m.n_position} "
                    f"and {m.n_heading} windows)")
        raise RobotMismatchError(f"{src}: {what}: {_wheel_cause(run, robot, m.position)}")
    if pos_bad and pos_unit is not None:
        raise LogFormatError(f"{src}: ground-truth positions look like {pos_unit}: they {moves}; "
                             "give them in metres")
    if pos_bad:
        raise LogFormatError(f"{src}: the ground-truth positions {moves}; are they in metres, "
                             "and is this the robot's file (radius_m, ticks_per_rev)?")
    if _near(m.heading, 180.0 / math.pi):
        raise LogFormatError(f"{src}: ground-truth headings look like degrees: they {turns}; "
                             "give them in radians")
    # Headings alone off by another factor: a flipped encoder_sign, a wrong beta_deg or arm_m
    # of the robot file, which the estimators' own checks name wheel by wheel.


def _wheel_cause(run: RunLog, robot: Robot, ratio: float) -> str:
    """The likely reason the wheels imply ``1/ratio`` times the ground truth's motion."""
    tpr = float(robot.ticks_per_rev)
    angles = run.meta.get("format") in ("mcap", "rosbag2")
    if angles and _near(ratio, math.pi / 180.0):
        extra = " (and they are not whole ticks)" if run.meta.get("tick_residual") else ""
        return (f"the joint positions look like degrees, not radians{extra}; "
                "JointState positions are wheel angles in rad")
    if not angles and _near(ratio, tpr / 360.0):
        return (f"the tick columns look like wheel angles in degrees (360 per revolution, the "
                f"robot counts {tpr:g}); give raw encoder ticks")
    if not angles and _near(ratio, tpr / (2.0 * math.pi)):
        return (f"the tick columns look like wheel angles in radians (the robot counts {tpr:g} "
                "per revolution); give raw encoder ticks")
    return (f"the wheels imply {1.0 / ratio:.3g}x the motion: is ticks_per_rev ({tpr:g}) or "
            "radius_m of the robot file this robot's, and are the ticks raw encoder counts?")


# ---------------------------------------------------------------------- wheels
def check_wheel_directions(run: RunLog, robot: Robot) -> None:
    """The robot's drive directions and encoder signs are the ones the ground truth shows.

    Each wheel's angle increments are predicted from the dense ground truth with the robot's
    wheel row (:func:`calib.robot_init.wheel_fixes`): a flipped sign, or a wheel given another
    wheel's direction (wheels listed in another order), explains them poorly, and every wheel's
    fix is named at once. Sparse poses, or too little motion, are not judged.

    Raises
    ------
    RobotMismatchError
        One message naming the fix for every wheel (``ok`` for those that match).
    """
    if not run.has_ground_truth or not _median_interval(run.gt_t) <= DENSE_GT_MAX_INTERVAL_S:
        return
    fixes = wheel_fixes(robot, [run])
    if fixes:
        raise RobotMismatchError(
            f"{run.source}: the drive directions and encoder signs of robot {robot.name!r} "
            f"contradict the data (its wheels predict the ticks from the ground truth "
            f"poorly): {'; '.join(fixes)} (omnical robot init --from LOG writes a robot file "
            "from the data)")


# ---------------------------------------------------------------------- time
def _median_interval(t: Array) -> float:
    return float(np.median(np.diff(t))) if t.size > 1 else math.nan


def _time_unit(interval_s: float) -> tuple[float, str] | None:
    """The smallest time unit that makes ``interval_s`` a plausible sampling interval."""
    for factor, name in TIME_UNITS:
        if interval_s / factor <= 1.0 / MIN_RATE_HZ:
            return factor, name
    return None


def _wheel_speed_p90(run: RunLog, robot: Robot) -> float:
    """90th percentile over windows of a second or more (at least one sample interval) of the
    fastest wheel's rim speed (m/s), on the run's own time base."""
    m_per_tick = 2.0 * np.pi / float(robot.ticks_per_rev) * robot.radius
    t = run.enc_t
    k = max(1, math.ceil(1.0 / _median_interval(t)))  # samples per window
    edges = np.append(np.arange(0, t.size - 1, k), t.size - 1)
    a, b = edges[:-1], edges[1:]
    if a.size == 0:
        return math.nan
    dist = np.abs(run.ticks[b] - run.ticks[a]) * m_per_tick[None, :]
    return float(np.quantile(dist.max(axis=1) / (t[b] - t[a]), 0.9))


def check_time_units(run: RunLog, robot: Robot | None = None) -> None:
    """Encoder and ground-truth stamps are in seconds.

    Encoders sampled slower than :data:`MIN_RATE_HZ` whose wheels (with a robot) barely move
    are stamped in another unit; so is a dense ground truth spanning at least 100 times the
    encoders' time.

    Raises
    ------
    TimestampError
        Naming the rate, the duration and the likely unit.
    """
    src = run.source
    enc_dt = _median_interval(run.enc_t)
    if run.enc_t.size >= MIN_RATE_SAMPLES and enc_dt > 1.0 / MIN_RATE_HZ:
        slow = robot is None or not _wheel_speed_p90(run, robot) >= SLOW_WHEELS_M_S
        unit = _time_unit(enc_dt)
        if slow and unit is not None:
            factor, name = unit
            raise TimestampError(
                f"{src}: encoder samples are {enc_dt:.4g} s apart ({1.0 / enc_dt:.3g} Hz) over "
                f"{run.duration:.4g} s; times look like {name} ({factor / enc_dt:.4g} Hz over "
                f"{run.duration / factor:.4g} s if they are); give times in seconds"
            )
    gt_dt = _median_interval(run.gt_t)
    if run.gt_t.size >= MIN_RATE_SAMPLES and gt_dt > 1.0 / MIN_RATE_HZ and run.duration > 0:
        gt_span = float(run.gt_t[-1] - run.gt_t[0])
        unit = _time_unit(gt_dt)
        if unit is not None and gt_span >= 100.0 * run.duration:
            factor, name = unit
            raise TimestampError(
                f"{src}: ground-truth poses are {gt_dt:.4g} s apart over {gt_span:.4g} s, the "
                f"encoders span {run.duration:.4g} s; ground-truth times look like {name}; give "
                "times in seconds"
            )


# ---------------------------------------------------------------------- together
def findings(run: RunLog, robot: Robot | None) -> list[OmnicalError]:
    """Every plausibility problem of ``run`` (time units, then the wheels' directions and signs,
    then motion units), not raised.

    Parameters
    ----------
    run : RunLog
        Fitted to ``robot`` if one is given.
    robot : Robot or None
        Without one only the time units are checked.

    Returns
    -------
    list of OmnicalError
        The exceptions :func:`check_run` would raise, first one first.
    """
    out: list[OmnicalError] = []
    try:
        check_time_units(run, robot)
    except LogError as exc:
        out.append(exc)
        return out  # the motion windows are meaningless on the wrong time base
    if robot is not None and run.has_ground_truth:
        try:
            check_wheel_directions(run, robot)
        except LogError as exc:
            out.append(exc)
            return out  # wrong wheels make the motion ratios meaningless too
        try:
            check_motion_units(run, robot)
        except LogError as exc:
            out.append(exc)
    return out


def check_run(run: RunLog, robot: Robot | None) -> None:
    """Raise the first of :func:`findings`, if any."""
    problems = findings(run, robot)
    if problems:
        raise problems[0]


def data_notes(run: RunLog) -> list[str]:
    """What a command that fits or evaluates ``run`` should say about its data, not an error:
    joint positions that are not whole ticks of the robot (``meta["tick_residual"]``, set by
    the MCAP reader), a hint that ticks_per_rev is not the log's.

    Returns
    -------
    list of str
        One line each, naming the run's source.
    """
    residual = run.meta.get("tick_residual")
    if not residual:
        return []
    return [f"{run.source}: joint positions are not whole ticks of the robot's resolution "
            f"({run.ticks_per_rev:g} ticks/rev; largest residual {float(residual):.2f} ticks): "
            "is ticks_per_rev right, and are the positions in rad?"]


# ---------------------------------------------------------------------- gaps
def _gaps(t: Array, stream: str) -> list[Gap]:
    if t.size < MIN_RATE_SAMPLES:
        return []
    d = np.diff(t)
    limit = max(GAP_MIN_S, GAP_FACTOR * float(np.median(d)))
    return [Gap(stream, float(t[k]), float(d[k])) for k in np.flatnonzero(d > limit)]


def find_gaps(run: RunLog) -> list[Gap]:
    """Dropouts of a dense ground truth or of the encoders inside their overlap, in time order.

    A gap is an interval longer than ``max(GAP_MIN_S, GAP_FACTOR x median interval)``. A
    ground truth sparser than :data:`DENSE_GT_MAX_INTERVAL_S` (poses measured by hand) has none.

    Returns
    -------
    list of Gap
    """
    lo, hi = run.overlap()
    if not math.isfinite(lo):
        return []
    gaps: list[Gap] = []
    if _median_interval(run.gt_t) <= DENSE_GT_MAX_INTERVAL_S:
        gaps += _gaps(run.gt_t, "ground truth")
    gaps += _gaps(run.enc_t, "encoders")
    gaps = [g for g in gaps if g.start_s + g.length_s > lo and g.start_s < hi]
    return sorted(gaps, key=lambda g: g.start_s)


def split_at_gaps(run: RunLog) -> tuple[list[RunLog], list[str]]:
    """The parts of ``run`` between its gaps (:func:`find_gaps`), and notes about them.

    Each part keeps the samples of every stream inside its span and is named ``NAME#k``
    (k from 1, counting the parts kept); ``meta["split"]`` says which run and gap it came from.
    Parts with less than :data:`MIN_PART_S` of ground truth or fewer than
    :data:`MIN_PART_SAMPLES` samples of either stream are dropped.

    Returns
    -------
    parts : list of RunLog
        ``[run]`` itself when it has no gap.
    notes : list of str
        One line per gap (start and length) and per dropped part.

    Raises
    ------
    LogFormatError
        If every part is too short.
    """
    gaps = find_gaps(run)
    if not gaps:
        return [run], []
    lo, hi = run.overlap()
    holes: list[list[float]] = []  # the gaps of both streams, overlapping ones merged
    for g in gaps:
        if holes and g.start_s <= holes[-1][1]:
            holes[-1][1] = max(holes[-1][1], g.start_s + g.length_s)
        else:
            holes.append([g.start_s, g.start_s + g.length_s])
    starts = [lo] + [h[1] for h in holes]
    ends = [h[0] for h in holes] + [hi]
    kept: list[RunLog] = []
    notes: list[str] = []
    for t0, t1 in zip(starts, ends, strict=True):
        if t1 <= t0:  # a gap at either end of the overlap leaves nothing before or after it
            continue
        part = run.between(t0, t1)
        n_gt = int(part.gt_t.size)
        span = float(part.gt_t[-1] - part.gt_t[0]) if n_gt > 1 else 0.0
        if span < MIN_PART_S or n_gt < MIN_PART_SAMPLES or part.enc_t.size < MIN_PART_SAMPLES:
            notes.append(f"{run.source}: dropped {t0:.3f}-{t1:.3f} s of run {run.name!r} "
                         f"between gaps ({span:.3g} s of ground truth, less than {MIN_PART_S:g} s)")
            continue
        kept.append(part)
    where = "; ".join(str(g) for g in gaps)
    if not kept:
        raise LogFormatError(f"{run.source}: run {run.name!r} has {where}, and no part between "
                             f"them holds {MIN_PART_S:g} s of ground truth")
    names = [f"{run.name}#{i}" for i in range(1, len(kept) + 1)]
    notes.insert(0, f"{run.source}: {where}; run {run.name!r} split into {', '.join(names)}")
    named = []
    for i, (part, name) in enumerate(zip(kept, names, strict=True), start=1):
        meta = dict(part.meta)
        meta["split"] = {"run": run.name, "part": i, "of": len(kept),
                         "gaps": [{"stream": g.stream, "start_s": g.start_s,
                                   "length_s": g.length_s} for g in gaps]}
        meta["warnings"] = [*part.meta.get("warnings", []), *notes]
        named.append(replace(part, name=name, meta=meta))
    return named, notes
