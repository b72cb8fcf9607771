"""A robot file for a new robot: a commented template, or one fitted from logs with ground truth.

:func:`fit_wheels` regresses every wheel's angle increments (in the counter's sign) on the
body-frame displacement of the ground truth over steps of :data:`STEP_S`. By CONVENTIONS
section 1, at zero skew

    encoder_sign_i * dphi_i = (1/r_i) [cos(beta_i) dx + sin(beta_i) dy + L_i dtheta],

so a wheel's coefficients ``(a, b, c)`` give its encoder sign (the sign of ``c``: the arm is
positive), its drive direction ``atan2(s b, s a)``, its radius ``1 / |(a, b)|`` and its arm
``|c| r``. The drive direction found is the actual one (``beta - skew``, with the mocap yaw
offset in it); :func:`robot_from_fits` rounds it to the nearest multiple of
:data:`BETA_GRID_DEG` within :data:`BETA_SNAP_DEG` (a nominal direction) and leaves the skew to
``omnical calibrate``. A mocap marker away from the centre shifts each fitted arm by
``m_y cos(beta) - m_x sin(beta)``, which cancels in the mean over a symmetric layout: the robot
file gets the mean radius and the mean arm on every wheel.

:func:`wheel_fixes` compares a robot (file) with such a fit and names, for every wheel, what to
change; :func:`calib.plausibility.check_wheel_directions` raises that list as one message.
:func:`robot_file_text` writes a robot as YAML with every field explained in comments
(:func:`template_text` for the template of ``omnical robot init``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import yaml

from calib._typing import Array
from calib.errors import InputError, LogError, OmnicalError
from calib.robot import ROBOT_FORMAT, Robot, Topics, Wheel
from calib.runlog import RunLog

__all__ = [
    "BETA_GRID_DEG",
    "BETA_SNAP_DEG",
    "MAX_DIRECTION_SE_DEG",
    "MIN_EXCITATION",
    "MIN_EXPLAINED",
    "MIN_FILE_SHARE",
    "MIN_SIGN_T",
    "STEP_S",
    "WheelFit",
    "WheelFits",
    "fit_wheels",
    "motion_steps",
    "nominal_direction",
    "robot_file_text",
    "robot_from_fits",
    "template_text",
    "wheel_fixes",
]

#: Length of the regression steps (s): long enough that mocap noise is small against the motion
#: in one step, short enough that the heading barely changes in it.
STEP_S = 0.2
#: Fewest steps with motion a fit needs.
MIN_STEPS = 20
#: Smallest ratio of the least to the largest singular value of the body displacements
#: ``(dx, dy, ARM_REF_M dtheta)`` of the runs together: below it they do not translate the robot
#: in two directions and turn it (one circle at one speed, a rotation on the spot, straight
#: lines), and the fitted directions are off by tens of degrees.
MIN_EXCITATION = 0.1
#: Arm (m) by which the turn enters the excitation: a small robot's.
ARM_REF_M = 0.1
#: And it determines a wheel's encoder sign when its spin coefficient is this many standard
#: errors from zero, and its drive direction when that has a standard error of at most
#: MAX_DIRECTION_SE_DEG (standard errors of white residuals, hence the wide margins): a robot
#: that only translates, or drives one circle at one speed, determines neither.
MIN_SIGN_T = 5.0
MAX_DIRECTION_SE_DEG = 10.0
#: Share of each wheel's angle increments (sum of squares) the fit must explain.
MIN_EXPLAINED = 0.9
#: Nominal drive directions are multiples of this (deg) when the fit lies within BETA_SNAP_DEG.
BETA_GRID_DEG = 15.0
BETA_SNAP_DEG = 5.0
#: A robot's wheel is wrong when its prediction of the wheel's angle increments from the
#: ground truth explains less than this share of them (:func:`wheel_fixes`). A right one
#: explains more than 0.95 even in one real circle with the marker off the centre, and a
#: nominal direction 30 deg from the true one (the largest skew the estimators' initialiser
#: accepts) about cos(30 deg)^2 = 0.75 in translation; a flipped sign or another wheel's
#: direction explains at most about half in motion that tells them apart.
MIN_FILE_SHARE = 0.7
#: ... and when another wheel's direction or the other sign explains it by this much better
#: (a nominal direction 25 deg from the true one may explain only 0.65 in a short run, but
#: nothing else explains it better).
CANDIDATE_GAIN = 0.25
#: The fix named for a wrong wheel is the candidate that explains it best by this margin.
CANDIDATE_MARGIN = 0.03
#: Radii and arms (m) a fit may give; outside them the logs' units or resolution are wrong.
PLAUSIBLE_RADIUS_M = (0.005, 1.0)
PLAUSIBLE_ARM_M = (0.02, 5.0)
#: Rounding of the fitted lengths written to a robot file (m).
LENGTH_ROUND_M = 1e-4


@dataclass(frozen=True)
class WheelFit:
    """One wheel as the data show it.

    Attributes
    ----------
    name : str
        Joint name (the log's).
    direction_deg : float
        Fitted actual drive direction in deg from body +x, CCW, in [0, 360).
    encoder_sign : int
        +1 or -1: the counter's sign relative to our positive wheel rotation.
    radius_m, arm_m : float
        Fitted radius and arm in m (the arm includes the marker offset's share).
    explained : float
        Share of the wheel's angle increments (sum of squares) the fit explains, 0..1.
    sign_t : float
        The spin coefficient over its standard error (how surely the sign is known).
    direction_se_deg : float
        Standard error of the drive direction (deg).
    """

    name: str
    direction_deg: float
    encoder_sign: int
    radius_m: float
    arm_m: float
    explained: float
    sign_t: float
    direction_se_deg: float


@dataclass(frozen=True)
class WheelFits:
    """The fit of every wheel of some runs (:func:`fit_wheels`).

    Attributes
    ----------
    wheels : tuple of WheelFit
        In the runs' wheel order.
    ticks_per_rev : float
        The resolution the wheel angles were computed with.
    steps : int
        Regression steps of :data:`STEP_S` used.
    """

    wheels: tuple[WheelFit, ...]
    ticks_per_rev: float
    steps: int


def motion_steps(run: RunLog, ticks_per_rev: float, step_s: float = STEP_S
                 ) -> tuple[Array, Array]:
    """Body-frame ground-truth displacements and wheel angle increments over steps of ``step_s``.

    Parameters
    ----------
    run : RunLog
        A run with ground truth.
    ticks_per_rev : float
        Ticks per wheel revolution.
    step_s : float
        Step length in s (the ground truth's own interval if that is longer); a step turns
        by less than half a turn, so the heading may wrap.

    Returns
    -------
    body : ndarray, shape (K, 3)
        ``(dx, dy, dtheta)`` of each step in the body frame at its middle heading (m, m, rad).
    angles : ndarray, shape (K, n)
        Wheel angle increments in rad, in the counter's sign.
    """
    lo, hi = run.overlap()
    inside = (run.gt_t >= lo) & (run.gt_t <= hi)
    t, pose = run.gt_t[inside], run.gt_pose[inside]
    if t.size < 2:
        return np.zeros((0, 3)), np.zeros((0, run.n_wheels))
    stride = max(1, round(step_s / float(np.median(np.diff(t)))))
    t, pose = t[::stride], pose[::stride]
    phi = run.ticks_at(t) * (2.0 * math.pi / ticks_per_rev)
    d = np.diff(pose, axis=0)
    d[:, 2] = (d[:, 2] + math.pi) % (2.0 * math.pi) - math.pi  # a heading that wraps, too
    mid = pose[:-1, 2] + 0.5 * d[:, 2]
    c, s = np.cos(mid), np.sin(mid)
    body = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1], d[:, 2]])
    return body, np.diff(phi, axis=0)


def fit_wheels(runs: Sequence[RunLog], ticks_per_rev: float | None = None) -> WheelFits:
    """Drive direction, encoder sign, radius and arm of every wheel from runs with ground truth.

    Parameters
    ----------
    runs : sequence of RunLog
        Runs of one robot (same wheel names, in the same order) with dense ground truth.
    ticks_per_rev : float, optional
        Ticks per wheel revolution of runs that do not record theirs; the runs that do must
        agree with it and with each other.

    Returns
    -------
    WheelFits

    Raises
    ------
    InputError
        Without runs, with runs of different wheels or resolutions (or one other than
        ``ticks_per_rev``), or without a resolution.
    LogError
        If the runs have too little ground truth, do not determine every wheel's sign and
        direction (:data:`MIN_SIGN_T`, :data:`MAX_DIRECTION_SE_DEG`), or a wheel's ticks do not
        follow the ground truth (:data:`MIN_EXPLAINED`).
    """
    if not runs:
        raise InputError("no runs to fit a robot from")
    names = runs[0].wheel_names
    for r in runs:
        if r.wheel_names != names:
            raise InputError(f"{r.source}: wheels {list(r.wheel_names)} differ from "
                             f"{list(names)} of {runs[0].source}; give logs of one robot")
    known = {float(r.ticks_per_rev) for r in runs if r.ticks_per_rev}
    if len(known) > 1:
        raise InputError(f"the logs record different tick resolutions {sorted(known)}; "
                         "give logs of one robot")
    if known and ticks_per_rev is not None and known != {float(ticks_per_rev)}:
        raise InputError(f"{runs[0].source}: the log records {known.pop():g} ticks per "
                         f"revolution, not {ticks_per_rev:g}")
    if ticks_per_rev is None and (not known or any(not r.ticks_per_rev for r in runs)):
        src = next((r.source for r in runs if not r.ticks_per_rev), runs[0].source)
        raise InputError(f"{src}: the log does not record its tick resolution; give "
                         "--ticks-per-rev or a --preset")
    tpr = float(ticks_per_rev) if ticks_per_rev is not None else known.pop()
    body, angles, where = _pooled_steps(runs, tpr)
    excitation = _excitation(body)
    coef, _, rank, _ = np.linalg.lstsq(body, angles, rcond=None)  # (3, n)
    k = body.shape[0]
    residual = angles - body @ coef
    total = np.sum(angles**2, axis=0)
    explained = 1.0 - np.sum(residual**2, axis=0) / np.where(total > 0, total, 1.0)
    inv = np.linalg.pinv(body.T @ body)
    wheels = []
    for i, name in enumerate(names):
        a, b, c = coef[:, i]
        var = float(np.sum(residual[:, i] ** 2)) / max(k - 3, 1)
        rim = math.hypot(a, b)
        across = np.array([-b, a]) / rim if rim > 0 else np.zeros(2)
        sign = 1 if c >= 0 else -1
        radius = 1.0 / rim if rim > 0 else math.inf
        wheels.append(WheelFit(
            name, math.degrees(math.atan2(sign * b, sign * a)) % 360.0, sign, radius,
            abs(float(c)) * radius, float(explained[i]),
            abs(float(c)) / math.sqrt(var * inv[2, 2]) if var * inv[2, 2] > 0 else math.inf,
            math.degrees(math.sqrt(var * float(across @ inv[:2, :2] @ across))) / rim
            if rim > 0 else math.inf))
    if rank < 3 or excitation < MIN_EXCITATION:
        raise LogError(
            f"{where}: the ground truth does not both translate the robot in two directions "
            f"and turn it (excitation {excitation:.3f}, at least {MIN_EXCITATION:g}), so it "
            "does not determine the wheels' directions and signs: drive the robot in all "
            "directions while turning")
    undetermined = [w for w in wheels if not (
        w.sign_t >= MIN_SIGN_T and w.direction_se_deg <= MAX_DIRECTION_SE_DEG)]
    if undetermined:
        worst = min(undetermined, key=lambda w: w.sign_t)
        raise LogError(
            f"{where}: the ground truth does not determine the wheels' directions and signs "
            f"(wheel {worst.name!r}: spin {worst.sign_t:.3g} standard errors from zero, at "
            f"least {MIN_SIGN_T:g}; direction +-{worst.direction_se_deg:.3g} deg, at most "
            f"{MAX_DIRECTION_SE_DEG:g}): drive the robot in all directions while turning")
    poor = [w for w in wheels if not w.explained >= MIN_EXPLAINED]
    if poor:
        listed = ", ".join(f"{w.name} {max(w.explained, 0.0):.0%}" for w in poor)
        raise LogError(f"{where}: the ground-truth motion explains too little of the wheel "
                       f"angles ({listed}; at least {MIN_EXPLAINED:.0%}): are the encoders and "
                       "the ground truth of the same runs, on one clock?")
    return WheelFits(tuple(wheels), float(tpr), int(k))


def _pooled_steps(runs: Sequence[RunLog], ticks_per_rev: float) -> tuple[Array, Array, str]:
    """:func:`motion_steps` of every run with ground truth, the steps without motion left
    out; and the runs' name for messages.

    Raises
    ------
    LogError
        With fewer than :data:`MIN_STEPS` steps.
    """
    pieces = [motion_steps(r, ticks_per_rev) for r in runs if r.has_ground_truth]
    body = np.vstack([p[0] for p in pieces] or [np.zeros((0, 3))])
    angles = np.vstack([p[1] for p in pieces] or [np.zeros((0, runs[0].n_wheels))])
    where = runs[0].source if len(runs) == 1 else f"{len(runs)} runs"
    moving = np.any(body != 0.0, axis=1)
    body, angles = body[moving], angles[moving]
    if body.shape[0] < MIN_STEPS:
        raise LogError(f"{where}: {body.shape[0]} steps of {STEP_S:g} s with ground-truth "
                       f"motion; fitting the wheels needs at least {MIN_STEPS}")
    return body, angles, where


def _excitation(body: Array) -> float:
    """Least over largest singular value of ``(dx, dy, ARM_REF_M dtheta)``."""
    sv = np.linalg.svd(body * [1.0, 1.0, ARM_REF_M], compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


def nominal_direction(direction_deg: float) -> float:
    """A fitted drive direction as a nominal one (deg in [0, 360)): the nearest multiple of
    :data:`BETA_GRID_DEG` within :data:`BETA_SNAP_DEG`, else rounded to 0.1 deg."""
    grid = BETA_GRID_DEG * round(direction_deg / BETA_GRID_DEG)
    out = grid if abs(direction_deg - grid) <= BETA_SNAP_DEG else round(direction_deg, 1)
    return float(out % 360.0)


def robot_from_fits(fits: WheelFits, name: str, topics: Topics | None = None) -> Robot:
    """The robot file of a fit: nominal drive directions, fitted signs, the mean radius and arm
    (rounded to :data:`LENGTH_ROUND_M`) on every wheel, zero skews.

    Raises
    ------
    LogError
        If the mean radius or arm is outside :data:`PLAUSIBLE_RADIUS_M` /
        :data:`PLAUSIBLE_ARM_M` (ground truth not in metres, or a wrong tick resolution).
    """
    radius = float(np.mean([w.radius_m for w in fits.wheels]))
    arm = float(np.mean([w.arm_m for w in fits.wheels]))
    for what, value, (lo, hi) in (("radius", radius, PLAUSIBLE_RADIUS_M),
                                  ("arm", arm, PLAUSIBLE_ARM_M)):
        if not lo <= value <= hi:
            raise LogError(
                f"the fitted wheel {what} is {value:.4g} m, outside {lo:g}..{hi:g} m: is the "
                f"ground truth in metres and radians, and {fits.ticks_per_rev:g} ticks per "
                "revolution the encoders' resolution?")
    digits = round(-math.log10(LENGTH_ROUND_M))
    radius, arm = round(radius, digits), round(arm, digits)
    wheels = tuple(Wheel(w.name, nominal_direction(w.direction_deg), w.encoder_sign,
                         radius, arm, 0.0) for w in fits.wheels)
    return Robot(name, fits.ticks_per_rev, wheels, topics or Topics())


def _share(y: Array, trans: Array, spin: Array) -> float:
    """Share of ``y`` (sum of squares) that ``k1 trans + k2 spin`` explains with the best
    ``k1, k2 >= 0``: a scale each for the translation and the rotation part of a prediction,
    so that ground truth in other units (mm, deg) changes nothing."""
    yy = float(y @ y)
    if yy <= 0:
        return 0.0
    a = np.column_stack([trans, spin])
    k = np.linalg.lstsq(a, y, rcond=None)[0]
    candidates = [k] if np.all(k >= 0) else []
    for j in range(2):
        c = a[:, j]
        cc = float(c @ c)
        v = np.zeros(2)
        v[j] = max(0.0, float(c @ y) / cc) if cc > 0 else 0.0
        candidates.append(v)
    return max(1.0 - float(np.sum((y - a @ v) ** 2)) / yy for v in candidates)


def wheel_fixes(robot: Robot, runs: Sequence[RunLog]) -> list[str] | None:
    """What to change in ``robot`` so that its wheels match the runs, for every wheel.

    Each wheel's angle increments (in the counter's sign) are predicted from the ground
    truth's body displacements with the robot's wheel row times its encoder sign, up to a
    positive scale of its translation and of its rotation part. A wheel is wrong when that
    prediction explains less than :data:`MIN_FILE_SHARE` of them (a flipped sign explains
    nothing; another wheel's direction little) and another of the robot's directions, or the
    other sign, explains :data:`CANDIDATE_GAIN` more. This judges motion that does not determine
    the directions too (a circle; but a rotation on the spot with the marker off the centre
    hides a flipped sign), and a marker away from the centre or skews of a few degrees do not
    make a right wheel wrong. The fix named for a wrong wheel is the sign and
    beta_deg among the robot's own wheels' that explains it best (a flipped sign, wheels
    listed in another order), else the fitted direction and sign (:func:`fit_wheels`) if the
    runs determine them.

    Parameters
    ----------
    robot : Robot
        Wheels in the order of the runs' tick columns.
    runs : sequence of RunLog
        Runs with dense ground truth; a run's own tick resolution is used, else the robot's.

    Returns
    -------
    list of str or None
        None when every wheel matches (or the runs hold too little motion to judge); else one
        entry per wheel, ``"wheels[i] 'name': ..."`` with the fields to set (or ``ok``).
    """
    tpr = next((float(r.ticks_per_rev) for r in runs if r.ticks_per_rev),
               float(robot.ticks_per_rev))
    if not runs or runs[0].n_wheels != robot.n_wheels:
        return None
    try:
        body, angles, _ = _pooled_steps(runs, tpr)
    except LogError:
        return None
    free = angles - body @ np.linalg.lstsq(body, angles, rcond=None)[0]
    if np.any(np.sum(free**2, axis=0) > (1.0 - MIN_EXPLAINED) * np.sum(angles**2, axis=0)):
        return None  # the ticks do not follow the ground truth: not this check's business
    rows = robot.wheel_matrix()

    def share(i: int, j: int, sign: int) -> float:
        return _share(angles[:, i], sign * body[:, :2] @ rows[j, :2],
                      sign * body[:, 2] * rows[j, 2])

    own = [share(i, i, w.encoder_sign) for i, w in enumerate(robot.wheels)]
    # The other candidates of each wheel: the robot's wheels' rows (its own one included) with
    # either sign, except its own row with its own sign; best first.
    ranked = [sorted(((share(i, j, sign), robot.wheels[j].beta_deg, sign)
                      for j in range(robot.n_wheels) for sign in (1, -1)
                      if (j, sign) != (i, w.encoder_sign)), reverse=True)
              for i, w in enumerate(robot.wheels)]
    wrong = [own[i] < MIN_FILE_SHARE and ranked[i][0][0] >= own[i] + CANDIDATE_GAIN
             for i in range(robot.n_wheels)]
    if not any(wrong):
        return None
    fits: WheelFits | None
    try:
        fits = fit_wheels(runs, tpr)
    except OmnicalError:
        fits = None
    out = []
    for i, w in enumerate(robot.wheels):
        if not wrong[i]:
            out.append(f"wheels[{i}] {w.name!r}: ok")
            continue
        # The best candidate, unless one with another fix comes close: then the fit's values.
        best = ranked[i][0]
        rival = next((c for c in ranked[i][1:] if c[1:] != best[1:]), None)
        if rival is None or rival[0] < best[0] - CANDIDATE_MARGIN:
            beta, sign = best[1], best[2]
        elif fits is not None:
            beta, sign = (nominal_direction(fits.wheels[i].direction_deg),
                          fits.wheels[i].encoder_sign)
        else:
            out.append(f"wheels[{i}] {w.name!r}: wrong (its direction and sign explain "
                       f"{max(own[i], 0.0):.0%} of its ticks, another wheel's or the other sign "
                       f"{best[0]:.0%}; the motion does not tell which)")
            continue
        changes = []
        if beta != w.beta_deg:
            changes.append(f"beta_deg {w.beta_deg:g} -> {beta:g}")
        if sign != w.encoder_sign:
            changes.append(f"encoder_sign {w.encoder_sign:+d} -> {sign:+d}")
        out.append(f"wheels[{i}] {w.name!r}: {', '.join(changes) or 'check radius_m, arm_m'}")
    return out


# ---------------------------------------------------------------------- YAML with comments
_HEADER = """\
# omnical robot file ({fmt}); a calibration file (omnical calibrate) shares its schema.
# Frames (REP-103): body x forward, y left, yaw counter-clockwise positive; lengths in m,
# angles in deg. Wheel i turns at the rate (rad/s, positive when its contact point moves along
# its drive direction beta - skew)
#   w_i = (1/r_i) [cos(beta_i - skew_i) vx + sin(beta_i - skew_i) vy + L_i cos(skew_i) omega]
# for the body twist (vx, vy, omega): a wheel with drive direction beta_deg sits at the angle
# beta_deg - 90 deg from the body +x axis (a CCW turn of the robot turns every wheel forward).
"""

_FIELDS = """\
# The schema of this file (format: omnical-robot/1; omnical-calibration/1 for calibrations).
format: {fmt}
# Robot name (free text; reports and calibration files carry it).
name: {name}
# Ticks per wheel revolution = counts per motor turn x quadrature factor x gear ratio
# (instead: encoder_cpr, quadrature and gear_ratio, whose product it is).
# Wheel angle in rad = ticks * 2 pi / ticks_per_rev.
ticks_per_rev: {tpr}
# One entry per wheel, in the encoders' order (CSV tick columns, OptiOdom ticks1..3; MCAP
# JointState positions are looked up by name):
#   name          joint name in the logs (JointState name, CSV column)
#   beta_deg      nominal drive direction: deg from body +x (forward), counter-clockwise
#                 towards +y (left); the direction the contact point moves when the wheel
#                 turns positive
#   encoder_sign  +1 if the counter counts up when the wheel turns positive (contact point
#                 moving along beta_deg), -1 if it counts down
#   radius_m      wheel radius (m)
#   arm_m         distance of the contact point from the robot's centre (m)
#   skew_deg      skew angle (deg): the actual drive direction is beta_deg - skew_deg; leave 0,
#                 omnical calibrate estimates it
wheels:
{wheels}
# ROS topics of the logs (optional; these are the defaults).
topics: {{joints: {joints}, pose: {pose}, imu: {imu}}}
"""


def _scalar(v: str) -> str:
    """A string as a YAML scalar (a JSON string is a YAML double-quoted one)."""
    return json.dumps(v, ensure_ascii=False)


def _number(v: float) -> str:
    """A number as a YAML scalar: whole numbers as integers, others as floats that YAML 1.1
    reads as floats (``1e-05`` would be a string; ``1.0e-05`` is a float)."""
    f = float(v)
    if f.is_integer() and abs(f) < 1e15:
        return repr(int(f))
    return _float(f)


def _float(v: float) -> str:
    text = repr(float(v))
    mantissa, e, exponent = text.partition("e")
    if e and "." not in mantissa:
        mantissa += ".0"
    if e and exponent[0] not in "+-":
        exponent = "+" + exponent
    return mantissa + e + exponent


def robot_file_text(robot: Robot, notes: Sequence[str] = ()) -> str:
    """``robot`` as a robot file (YAML) with every field explained in comments.

    Parameters
    ----------
    robot : Robot
    notes : sequence of str
        Extra comment lines after the header (where the values came from).

    Returns
    -------
    str
        Text that :meth:`calib.robot.Robot.from_yaml` reads back as ``robot``.
    """
    rows = []
    for w in robot.wheels:
        rows.append(f"  - {{name: {_scalar(w.name)}, beta_deg: {_float(w.beta_deg)}, "
                    f"encoder_sign: {int(w.encoder_sign)}, radius_m: {_float(w.radius_m)}, "
                    f"arm_m: {_float(w.arm_m)}, skew_deg: {_float(w.skew_deg)}}}")
    header = _HEADER.format(fmt=ROBOT_FORMAT)
    extra = "".join(f"# {line}\n" for note in notes for line in note.splitlines())
    body = _FIELDS.format(fmt=ROBOT_FORMAT, name=_scalar(robot.name),
                          tpr=_number(robot.ticks_per_rev), wheels="\n".join(rows),
                          joints=_scalar(robot.topics.joints), pose=_scalar(robot.topics.pose),
                          imu=_scalar(robot.topics.imu))
    text = header + extra + body
    back = Robot.from_dict(yaml.safe_load(text), "<robot file text>")
    if back != robot:  # a value YAML would read otherwise: a bug here, not bad input
        raise ValueError(f"robot file text does not read back as robot {robot.name!r}")
    return text


def template_text(name: str = "my_robot", topics: Topics | None = None) -> str:
    """The template of ``omnical robot init`` without logs: the seed robot's values (OMR IV)
    under the name ``name`` (and ``topics``, default the standard ones), to be replaced by the
    user's."""
    robot = replace(Robot.nominal_omr4().with_name(name), topics=topics or Topics())
    return robot_file_text(robot, (
        "A template: replace every value by your robot's (these are the seed's OMR IV).",
        "omnical robot init --from LOG... -o R.yaml fits beta_deg, encoder_sign, radius_m and",
        "arm_m from logs with ground truth instead.",
    ))
