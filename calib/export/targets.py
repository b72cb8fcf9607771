"""Export targets by name (:data:`EXPORTERS`) and :func:`export`, which fits one to a
calibration."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from calib.errors import InputError
from calib.export.controller import joint_mapping
from calib.export.fit import fit_omni_wheel_drive
from calib.export.motions import motion_from_run, reference_motion
from calib.export.values import ControllerFit, ExportOptions
from calib.robot import Calibration, check_uncertainty
from calib.ros_names import check_joint_name
from calib.runlog import RunLog


def _check_omni_wheel_drive(calibration: Calibration) -> None:
    joint_mapping(calibration.robot)
    for w in calibration.robot.wheels:
        check_joint_name(w.name, "wheel name (a joint of wheel_names)")
    check_uncertainty(calibration)


def _export_omni_wheel_drive(calibration: Calibration, runs: Sequence[RunLog],
                             options: ExportOptions) -> ControllerFit:
    robot = calibration.robot
    if runs:
        motions = [motion_from_run(r, robot, options.rate_hz) for r in runs]
        return fit_omni_wheel_drive(calibration, motions, options, "logs")
    motions = reference_motion(robot, options.reference_speed_m_s,
                               options.reference_yaw_rate_rad_s, options.horizon_s,
                               options.rate_hz)
    return fit_omni_wheel_drive(calibration, motions, options, "reference")


@dataclass(frozen=True)
class Exporter:
    """An export target: a cheap check of the calibration, and the export itself."""

    check: Callable[[Calibration], None]
    run: Callable[[Calibration, Sequence[RunLog], ExportOptions], ControllerFit]


#: Export targets by name.
EXPORTERS: Mapping[str, Exporter] = {
    "omni-wheel-drive-controller": Exporter(_check_omni_wheel_drive, _export_omni_wheel_drive),
}
#: Names of the export targets.
TARGETS: tuple[str, ...] = tuple(EXPORTERS)


def check_exportable(calibration: Calibration, target: str) -> None:
    """Raise :class:`InputError` unless ``target`` exists and can take ``calibration``.

    Cheap (no logs, no fit): the command line calls it before reading any log.
    """
    if target not in EXPORTERS:
        raise InputError(f"unknown export target {target!r}: expected one of {list(TARGETS)}")
    EXPORTERS[target].check(calibration)


def export(calibration: Calibration, target: str, runs: Sequence[RunLog] = (),
           options: ExportOptions | None = None) -> ControllerFit:
    """Fit an export target's model to a calibration.

    Parameters
    ----------
    calibration : Calibration
    target : str
        One of :data:`TARGETS`.
    runs : sequence of RunLog, optional
        The calibration logs (wheels in the calibration's order); without them a reference
        motion stands in.
    options : ExportOptions, optional

    Returns
    -------
    ControllerFit

    Raises
    ------
    InputError
        For an unknown target or a calibration the target cannot take.
    """
    check_exportable(calibration, target)
    return EXPORTERS[target].run(calibration, runs, options or ExportOptions())
