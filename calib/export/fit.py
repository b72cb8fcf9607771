"""The fit of the controller's model to a calibration (:func:`fit_omni_wheel_drive`): its
geometry, what it drops, its leftover, and the covariances it publishes."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from calib import kinematics, se2
from calib.errors import InputError
from calib.export.controller import (
    JointMapping,
    controller_robot,
    controller_twist,
    joint_mapping,
)
from calib.export.motions import Motion
from calib.export.values import ControllerFit, ExportOptions, OmniWheelDriveParams
from calib.robot import Calibration, Robot, check_uncertainty
from calib.types import Array, IntArray

#: Variance written for z, roll and pitch (and their rates), which a planar robot never measures.
UNUSED_VARIANCE = 1e6
#: Largest pose yaw standard deviation the export writes (rad): beyond half a turn the heading
#: is unknown and the variance means nothing.
MAX_POSE_YAW_STD_RAD = math.pi
#: RMS velocity error of the fitted controller, as a fraction of the RMS speed, above which
#: the export warns that the controller's model cannot follow the calibration.
LEFTOVER_WARN_FRACTION = 0.05



# ------------------------------------------------------------------ calibration uncertainty
def parameter_covariance(calibration: Calibration) -> tuple[Array, str]:
    """Covariance of the per-wheel parameters ``q = (alpha_1..n, r_1..n, L_1..n)``.

    Parameters
    ----------
    calibration : Calibration
        Its ``covariance`` (report units: skews in deg, lengths in m) over the model's
        parameter names, else its per-wheel ``std``.

    Returns
    -------
    covariance : ndarray, shape (3n, 3n)
        In rad and m.
    source : str
        ``covariance``, ``std`` or ``none`` (then zeros: a truth file from the simulator).
    """
    robot = calibration.robot
    n = robot.n_wheels
    model = kinematics.ParamModel.named(calibration.model, n)
    order = list(calibration.covariance_order)
    if calibration.covariance is not None and all(name in order for name in model.names):
        idx = [order.index(name) for name in model.names]
        scale = model.display_scale()
        cov_p = calibration.covariance[np.ix_(idx, idx)] / np.outer(scale, scale)
        return model.expansion @ cov_p @ model.expansion.T, "covariance"
    if calibration.std is not None:
        s = calibration.std
        std = np.array([math.radians(w["skew_deg"]) for w in s] + [w["radius_m"] for w in s]
                       + [w["arm_m"] for w in s])
        if np.all(np.isfinite(std)):
            return np.diag(std**2), "std"
    return np.zeros((3 * n, 3 * n)), "none"



# ------------------------------------------------------------------ the fit
def _check_motions(motions: Sequence[Motion], n: int) -> None:
    if not motions:
        raise InputError("the export needs at least one motion (logs or a reference motion)")
    for m in motions:
        inc = np.asarray(m.increments)
        if inc.ndim != 2 or inc.shape[1] != n or inc.shape[0] < 2:
            raise InputError(f"motion {m.name!r}: increments must have shape (N >= 2, {n}), "
                             f"got {inc.shape}")
        if not np.all(np.isfinite(inc)):
            raise InputError(f"motion {m.name!r}: increments contain NaN or infinite values")
        if not (math.isfinite(m.dt_s) and m.dt_s > 0):
            raise InputError(f"motion {m.name!r}: dt_s must be positive, got {m.dt_s}")


def _windows(n_steps: int, m: int) -> tuple[IntArray, IntArray]:
    """Start and end indices of windows of ``m`` steps every ``max(1, m // 4)`` steps."""
    m = min(m, n_steps)
    starts = np.arange(0, n_steps - m + 1, max(1, m // 4), dtype=np.int64)
    return starts, starts + m


def _track(f_matrix: Array, inc: Array) -> Array:
    return se2.integrate(np.zeros(3), inc @ f_matrix.T)


def fit_omni_wheel_drive(calibration: Calibration, motions: Sequence[Motion],
                         options: ExportOptions | None = None,
                         motion_source: str = "logs") -> ControllerFit:
    """Fit the controller's model to a calibration and measure what it leaves over.

    Parameters
    ----------
    calibration : Calibration
        Three wheels, nominal drive directions evenly spaced.
    motions : sequence of Motion
        Wheel increments (logs via :func:`motion_from_run`, or :func:`reference_motion`).
    options : ExportOptions, optional
    motion_source : str
        ``logs`` or ``reference``, for the report.

    Returns
    -------
    ControllerFit

    Raises
    ------
    InputError
        For a robot the controller cannot take (see :func:`joint_mapping`) or bad motions.
    """
    opts = options or ExportOptions()
    robot = calibration.robot
    mapping = joint_mapping(robot)
    check_uncertainty(calibration)
    _check_motions(motions, robot.n_wheels)
    geo = _fit_geometry(robot, mapping, motions)
    warnings = list(geo.warnings)
    cov_q, cov_source = parameter_covariance(calibration)
    if cov_source == "none":
        warnings.append("the calibration has no covariance or std: the covariances leave the "
                        "calibration uncertainty out")
    errors = _motion_errors(robot, geo, motions, cov_q, opts)
    twist = _twist_variance(robot, geo, motions, cov_q, opts)
    pose = _pose_variance(robot, geo, errors)
    xy = 0.5 * (pose["total"][0] + pose["total"][1])
    big = UNUSED_VARIANCE
    params = OmniWheelDriveParams(
        wheel_names=tuple(robot.wheels[j].name for j in mapping.order),
        wheel_offset_rad=geo.offset, robot_radius_m=geo.robot_radius,
        wheel_radius_m=geo.wheel_radius,
        pose_variance=(float(xy), float(xy), big, big, big, float(pose["total"][2])),
        twist_variance=(float(twist["total"][0]), float(twist["total"][1]), big, big, big,
                        float(twist["total"][2])),
    )
    _check_variances(params, cov_source)
    cov_parts = {
        "parameter_source": cov_source, "horizon_s": errors.horizon_s, "rate_hz": opts.rate_hz,
        "slip": opts.slip,
        "twist": {k: [float(x) for x in v] for k, v in twist.items() if k != "total"},
        "pose": {k: [float(x) for x in v] for k, v in pose.items() if k != "total"},
        "axes": ["x", "y", "yaw"],
    }
    reversed_joints = tuple(w.name for w, r in zip(robot.wheels, mapping.reverse, strict=True)
                            if r)
    return ControllerFit(
        params=params, mapping=mapping, reversed_joints=reversed_joints,
        motion_source=motion_source, success=geo.success, message=geo.message,
        rms_velocity_error_m_s=geo.rms_error, rms_speed_m_s=geo.rms_speed,
        dropped=_dropped(robot, mapping, geo), leftover=tuple(errors.leftover),
        leftover_summary=_leftover_summary(errors.leftover), covariance_parts=cov_parts,
        warnings=tuple(warnings),
    )


@dataclass(frozen=True)
class _Geometry:
    """The fitted controller geometry and the model matrices both dead reckonings use."""

    offset: float  # wheel_offset, rad
    robot_radius: float  # m
    wheel_radius: float  # m
    f_cal: Array  # (3, n) the calibration's forward matrix
    f_ctrl: Array  # (3, n) the controller's
    rates: Array  # (N, n) wheel rates of all motions, rad/s
    xi_cal: Array  # (N, 3) the calibration's twist of them
    rms_error: float  # m/s on the wheel circle
    rms_speed: float
    success: bool
    message: str
    warnings: tuple[str, ...]


def _fit_geometry(robot: Robot, mapping: JointMapping, motions: Sequence[Motion]) -> _Geometry:
    """``(wheel_offset, robot_radius, wheel_radius)`` by least squares on the twist error of the
    points on the wheel circle; its RMS against the speed, with a warning above
    :data:`LEFTOVER_WARN_FRACTION`."""
    w_cal = robot.wheel_matrix()
    f_cal = kinematics.forward_matrix(w_cal)
    arm = float(np.mean(robot.arm))
    weight = np.array([1.0, 1.0, arm])
    rates = np.concatenate([np.asarray(m.increments, dtype=float) / m.dt_s for m in motions])
    xi_cal = rates @ f_cal.T
    joint = mapping.to_controller(rates)

    def residual(x: Array) -> Array:
        return ((controller_twist(x[0], x[1], x[2], joint) - xi_cal) * weight).ravel()

    x0 = np.array([mapping.nominal_offset_rad,
                   float(np.mean(robot.arm * np.cos(robot.skew))), float(np.mean(robot.radius))])
    if not np.any(rates):
        raise InputError("the motions never turn a wheel: nothing to fit the controller to")
    sol = least_squares(residual, x0, x_scale=np.array([1.0, arm, float(robot.radius.mean())]),
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    offset, radius_r, wheel_r = float(se2.wrap_angle(sol.x[0])), float(sol.x[1]), float(sol.x[2])
    if not (radius_r > 0 and wheel_r > 0):
        raise InputError(f"the fit gave a non-positive robot or wheel radius ({radius_r:.4g}, "
                         f"{wheel_r:.4g} m): the calibration is not an omni-wheel drive")
    ctrl = controller_robot(robot, offset, radius_r, wheel_r, mapping)
    f_ctrl = kinematics.forward_matrix(ctrl.wheel_matrix())
    err = (rates @ f_ctrl.T - xi_cal) * weight
    rms_err = float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    rms_speed = float(np.sqrt(np.mean(np.sum((xi_cal * weight) ** 2, axis=1))))
    warnings = []
    if rms_err > LEFTOVER_WARN_FRACTION * rms_speed:
        warnings.append(
            f"the controller's model misses the calibrated velocity by "
            f"{100 * rms_err / rms_speed:.1f} % of the speed (RMS {rms_err * 1e3:.1f} mm/s of "
            f"{rms_speed * 1e3:.1f} mm/s), more than {100 * LEFTOVER_WARN_FRACTION:g} %: it "
            f"cannot express this calibration's unequal skews, radii or arms, and its odometry "
            f"and commands will be off by about that much")
    if not sol.success:
        warnings.append(f"the least-squares fit did not converge: {sol.message}")
    return _Geometry(offset, radius_r, wheel_r, f_cal, f_ctrl, rates, xi_cal, rms_err,
                     rms_speed, bool(sol.success), str(sol.message), tuple(warnings))


def _dropped(robot: Robot, mapping: JointMapping, geo: _Geometry) -> tuple[dict[str, Any], ...]:
    """What the controller's model drops, wheel by wheel (in the calibration's wheel order)."""
    n = robot.n_wheels
    dropped = []
    for k, j in enumerate(mapping.order):
        w = robot.wheels[j]
        direction = math.radians(w.beta_deg - w.skew_deg)
        ctrl_direction = geo.offset + 2.0 * math.pi * k / n + math.pi / 2.0
        dropped.append((j, {
            "name": w.name, "skew_deg": w.skew_deg,
            "direction_residual_deg": math.degrees(float(se2.wrap_angle(direction
                                                                        - ctrl_direction))),
            "radius_residual_mm": (w.radius_m - geo.wheel_radius) * 1e3,
            "arm_residual_mm": (w.arm_m * math.cos(math.radians(w.skew_deg))
                                - geo.robot_radius) * 1e3,
        }))
    dropped.sort(key=lambda item: item[0])
    return tuple(d for _, d in dropped)


@dataclass
class _MotionErrors:
    """Per motion the leftover of the controller's dead reckoning, and over the horizon's
    windows the pose errors of each source, shapes (W, 3)."""

    leftover: list[dict[str, Any]] = field(default_factory=list)
    model: list[Array] = field(default_factory=list)
    parameters: list[Array] = field(default_factory=list)
    slip: list[Array] = field(default_factory=list)
    horizon_s: float = 0.0


def _motion_errors(robot: Robot, geo: _Geometry, motions: Sequence[Motion], cov_q: Array,
                   opts: ExportOptions) -> _MotionErrors:
    """Both models dead-reckon every motion: the leftover, and over windows of the horizon the
    model difference, the parameter covariance (finite differences) and the slip and walk."""
    n = robot.n_wheels
    q0 = np.concatenate([robot.skew, robot.radius, robot.arm])
    steps_q = np.concatenate([np.full(n, 1e-6), robot.radius * 1e-6, robot.arm * 1e-6])
    out = _MotionErrors()
    for m in motions:
        inc = np.asarray(m.increments, dtype=float)
        cal_track = _track(geo.f_cal, inc)
        ctrl_track = _track(geo.f_ctrl, inc)
        out.leftover.append(_leftover(m, inc, cal_track, ctrl_track, geo))
        starts, ends = _windows(inc.shape[0], max(1, round(opts.horizon_s / m.dt_s)))
        out.horizon_s = max(out.horizon_s, float((ends[0] - starts[0]) * m.dt_s))
        rel_cal = se2.between(cal_track[starts], cal_track[ends])
        out.model.append(se2.between(rel_cal, se2.between(ctrl_track[starts], ctrl_track[ends])))
        if np.any(cov_q):
            jac = np.empty((starts.size, 3, 3 * n))
            for k in range(3 * n):
                q = q0.copy()
                q[k] += steps_q[k]
                fk = kinematics.forward_matrix(kinematics.wheel_matrix(robot.beta, q[:n],
                                                                       q[n:2 * n], q[2 * n:]))
                tk = _track(fk, inc)
                jac[:, :, k] = se2.between(rel_cal, se2.between(tk[starts], tk[ends])) / steps_q[k]
            out.parameters.append(np.einsum("wik,kl,wil->wi", jac, cov_q, jac))
        else:
            out.parameters.append(np.zeros((starts.size, 3)))
        if opts.slip or opts.wheel_walk:
            # (N, n) per-step angle variance: the slip's and the walk's
            step_var = ((opts.slip or 0.0)**2 * 1e-3 / m.dt_s) * inc**2 \
                + opts.wheel_walk**2 * m.dt_s
            disp_var = step_var @ (geo.f_cal**2).T  # (N, 3) body displacement variance
            cum = np.concatenate([np.zeros((1, 3)), np.cumsum(disp_var, axis=0)])
            out.slip.append(cum[ends] - cum[starts])
        else:
            out.slip.append(np.zeros((starts.size, 3)))
    return out


def _leftover(m: Motion, inc: Array, cal_track: Array, ctrl_track: Array,
              geo: _Geometry) -> dict[str, Any]:
    """Position (m) and heading (deg) differences of the two dead reckonings of one motion."""
    cal_heading = np.concatenate([[0.0], np.cumsum(inc @ geo.f_cal[2])])
    ctrl_heading = np.concatenate([[0.0], np.cumsum(inc @ geo.f_ctrl[2])])
    pos = np.hypot(*(ctrl_track[:, :2] - cal_track[:, :2]).T)
    head = np.degrees(np.abs(ctrl_heading - cal_heading))
    return {
        "name": m.name, "duration_s": inc.shape[0] * m.dt_s,
        "path_length_m": float(np.sum(np.hypot(*np.diff(cal_track[:, :2], axis=0).T))),
        "final_position_m": float(pos[-1]), "mean_position_m": float(pos.mean()),
        "max_position_m": float(pos.max()), "final_heading_deg": float(head[-1]),
        "mean_heading_deg": float(head.mean()),
    }


def _leftover_summary(leftover: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The leftover over all motions: means and maxima of the final differences."""
    fp = np.array([d["final_position_m"] for d in leftover])
    fh = np.array([d["final_heading_deg"] for d in leftover])
    return {
        "motions": len(leftover),
        "mean_final_position_m": float(fp.mean()), "max_final_position_m": float(fp.max()),
        "mean_mean_position_m": float(np.mean([d["mean_position_m"] for d in leftover])),
        "mean_final_heading_deg": float(fh.mean()), "max_final_heading_deg": float(fh.max()),
        "mean_final_position_per_path": float(np.sum(fp) / max(
            1e-12, sum(d["path_length_m"] for d in leftover))),
    }


def _twist_variance(robot: Robot, geo: _Geometry, motions: Sequence[Motion], cov_q: Array,
                    opts: ExportOptions) -> dict[str, Array]:
    """Twist variances (vx, vy, omega) by source, averaged over the samples, and their total."""
    rates, f_ctrl = geo.rates, geo.f_ctrl
    dt_all = np.concatenate([np.full(np.shape(m.increments)[0], m.dt_s) for m in motions])
    model = np.mean(((rates @ f_ctrl.T) - geo.xi_cal) ** 2, axis=0)
    if np.any(cov_q):
        _, dxi = kinematics.forward_kinematics_jacobian(robot.beta, robot.skew, robot.radius,
                                                        robot.arm, rates)
        param = np.mean(np.einsum("nik,kl,nil->ni", dxi, cov_q, dxi), axis=0)
    else:
        param = np.zeros(3)
    tick = 2.0 * math.pi / robot.ticks_per_rev
    fsq = (f_ctrl**2).sum(axis=1)  # (3,): sum over wheels of F_ij^2
    quant = fsq * float(np.mean(tick**2 / 6.0 / dt_all**2))
    slip = (np.mean((opts.slip**2 * 1e-3 / dt_all)[:, None] * rates**2 @ (f_ctrl**2).T, axis=0)
            if opts.slip else np.zeros(3))
    if opts.wheel_walk:  # the walk's rate noise over one period, walk^2 / dt per wheel
        slip = slip + float(np.mean(opts.wheel_walk**2 / dt_all)) * fsq
    return {"model": model, "parameters": param, "slip": slip, "quantisation": quant,
            "total": model + param + quant + slip}


def _pose_variance(robot: Robot, geo: _Geometry, errors: _MotionErrors) -> dict[str, Array]:
    """Pose variances (x, y, yaw) after the horizon by source, and their total."""
    model = np.mean(np.concatenate(errors.model) ** 2, axis=0)
    param = np.mean(np.concatenate(errors.parameters), axis=0)
    slip = np.mean(np.concatenate(errors.slip), axis=0)
    tick = 2.0 * math.pi / robot.ticks_per_rev
    quant = (geo.f_ctrl**2).sum(axis=1) * tick**2 / 6.0
    return {"model": model, "parameters": param, "slip": slip, "quantisation": quant,
            "total": model + param + slip + quant}


def _check_variances(params: OmniWheelDriveParams, cov_source: str) -> None:
    """Refuse a pose or twist variance of x, y or yaw that is not finite and below
    :data:`UNUSED_VARIANCE` (what the file says of the axes a planar robot never measures), and
    a pose yaw standard deviation above :data:`MAX_POSE_YAW_STD_RAD` (no heading known)."""
    axes = ("x", "y", "z", "roll", "pitch", "yaw")
    why = (f"the calibration's uncertainty ({cov_source}), its slip or the horizon is too large "
           "to give the controller a covariance")
    for kind, values, units in (("pose", params.pose_variance, ("m^2", "rad^2")),
                                ("twist", params.twist_variance, ("m^2/s^2", "rad^2/s^2"))):
        for k in (0, 1, 5):
            v = values[k]
            if not (math.isfinite(v) and v < UNUSED_VARIANCE):
                unit = units[1] if k == 5 else units[0]
                raise InputError(f"the exported {kind} variance of {axes[k]} would be {v:.3g} "
                                 f"{unit}, not below the {UNUSED_VARIANCE:g} written for the axes "
                                 f"a planar robot never measures: {why}")
    yaw = params.pose_variance[5]
    if yaw > MAX_POSE_YAW_STD_RAD**2:
        raise InputError(f"the exported pose variance of yaw would be {yaw:.3g} rad^2 (sd "
                         f"{math.degrees(math.sqrt(yaw)):.0f} deg), more than a heading can be "
                         f"uncertain ({math.degrees(MAX_POSE_YAW_STD_RAD):.0f} deg sd): {why}")
