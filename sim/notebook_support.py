"""What the notebooks compute and plot, as functions the tests can call.

The notebooks in ``notebooks/`` hold no logic of their own: each cell calls one of these (or a
library function) and prints or plots the result.

- :func:`skew_paths`, :func:`drift_against_skew` and :func:`plot_skew_paths`,
  :func:`plot_drift`: ``kinematics_skew.ipynb``, the seed's Fig. 3 (the path a robot drives
  for the wheel commands of the nominal model, when its wheels are skewed; and with the
  dynamics of motors and platform);
- :func:`plot_optiodom_summary`, :func:`plot_optiodom_runs`: ``optiodom.ipynb``, the real
  robot's study of :func:`calib.studies.optiodom_study`;
- :func:`plot_normalised_errors`, :func:`plot_rmse_against_bound`: ``estimation_error.ipynb``,
  the error study of :func:`sim.validation.summarise`;
- :func:`plot_gyro_effect`: ``odometry_ekf.ipynb``, the filter cases of
  :func:`calib.studies.filter_runs` per robot, with and without the gyro;
- :func:`plot_fix_zscores`, :func:`plot_fix_std_ratio`, :func:`plot_fix_layouts`:
  ``pose_fixes.ipynb``, the batch of :mod:`sim.fix_study` and the runs' layouts;
- :func:`fast_mode`: the notebooks' small settings under ``OMNICAL_FAST=1`` (CI).

The plots draw on the Agg backend (:func:`calib.report.pyplot`) and return the figure; a
notebook shows it with IPython's ``display`` after ``%matplotlib inline``, which registers the
PNG formatter (CI sets ``MPLBACKEND=Agg``, so the kernel would not do it by itself).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calib.errors import InputError
from calib.evaluate import dead_reckon_run
from calib.report import pyplot
from calib.robot import Robot
from calib.runlog import RunLog
from calib.studies import LIN_ET_AL, FilterCase, RealRobotStudy
from calib.types import Array
from sim.kinematic import simulate_kinematic
from sim.plan import PlannedRun
from sim.sensors import SensorSettings, simulate_run
from sim.trajectories import Trajectory, waypoints
from sim.validation import draw_normalised

__all__ = [
    "FIG3_WAYPOINTS",
    "SkewPaths",
    "drift_against_skew",
    "fast_mode",
    "fig3_trajectory",
    "plot_drift",
    "plot_fix_layouts",
    "plot_fix_std_ratio",
    "plot_fix_zscores",
    "plot_gyro_effect",
    "plot_normalised_errors",
    "plot_optiodom_runs",
    "plot_optiodom_summary",
    "plot_rmse_against_bound",
    "plot_skew_paths",
    "skew_paths",
    "skewed",
]

#: Environment variable that selects the notebooks' fast settings (set by ``make test``).
FAST_ENV = "OMNICAL_FAST"

#: A waypoint path in the seed's form ``[x, y, v, omega]`` (m, m, m/s, rad/s): an L-shaped
#: drive out and back with turns on the way, like the seed's Fig. 3 example.
FIG3_WAYPOINTS = np.array([[0.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.4, 0.0], [2.0, 1.5, 0.4, 0.6],
                           [0.5, 1.5, 0.4, 0.0], [0.0, 0.0, 0.4, -0.6]])


def fast_mode() -> bool:
    """True when ``OMNICAL_FAST`` is set to anything but ``""`` or ``"0"``."""
    return os.environ.get(FAST_ENV, "") not in ("", "0")


def fig3_trajectory() -> Trajectory:
    """The waypoint trajectory of :data:`FIG3_WAYPOINTS`."""
    return waypoints(FIG3_WAYPOINTS, name="fig3 waypoints")


def skewed(robot: Robot, skews_deg: ArrayLike) -> Robot:
    """``robot`` with its wheels' skew angles set to ``skews_deg`` (deg, one per wheel).

    Raises
    ------
    InputError
        If the number of skews is not the number of wheels, or one is not finite.
    """
    s = np.asarray(skews_deg, dtype=float)
    if s.shape != (robot.n_wheels,) or not np.all(np.isfinite(s)):
        raise InputError(f"expected {robot.n_wheels} finite skew angles in deg, got {s.tolist()}")
    return replace(robot, name=f"{robot.name} skewed",
                   wheels=tuple(replace(w, skew_deg=float(a)) for w, a in zip(robot.wheels, s,
                                                                              strict=True)))


@dataclass(frozen=True)
class SkewPaths:
    """Paths of robots driven by the same wheel commands (those of the nominal model).

    Attributes
    ----------
    t : ndarray, shape (N,)
        Stamps, s.
    paths : dict of str to ndarray, shape (N, 3)
        ``"commanded"`` (the nominal robot: exactly the command), ``"skewed"`` (the skewed
        robot, kinematic) and, if asked, ``"skewed, dynamic"`` (the skewed robot with motors,
        gearheads and platform inertia, :mod:`sim.dynamic`); poses in m, m, rad.
    wheel_rates : ndarray, shape (N - 1, n)
        The common wheel commands, rad/s.
    skews_deg : ndarray, shape (n,)
    """

    t: Array
    paths: dict[str, Array]
    wheel_rates: Array = field(repr=False)
    skews_deg: Array

    def final_offsets(self) -> dict[str, float]:
        """Distance of each path's end from the commanded end, m."""
        end = self.paths["commanded"][-1, :2]
        return {k: float(np.hypot(*(p[-1, :2] - end))) for k, p in self.paths.items()}

    def final_headings_deg(self) -> dict[str, float]:
        """Heading of each path's end minus the commanded one, deg."""
        end = self.paths["commanded"][-1, 2]
        return {k: float(np.degrees(p[-1, 2] - end)) for k, p in self.paths.items()}


def skew_paths(nominal: Robot, skews_deg: ArrayLike, trajectory: Trajectory | None = None,
               step_hz: float = 1000.0, dynamic: bool = False,
               rng: np.random.Generator | None = None) -> SkewPaths:
    """Drive the nominal and a skewed robot with the same wheel commands.

    The wheel commands are the nominal inverse kinematics of the trajectory's twist
    (``drive="wheels"`` of :func:`sim.kinematic.simulate_kinematic`, no slip); the nominal
    robot then drives exactly the command, the skewed one drifts away (the seed's Fig. 3).

    Parameters
    ----------
    nominal : Robot
    skews_deg : array_like, shape (n,)
        Skew angles of the skewed robot, deg.
    trajectory : Trajectory, optional
        Default :func:`fig3_trajectory`.
    step_hz : float
        Integration rate, Hz.
    dynamic : bool
        Also the skewed robot in the dynamic mode (set-points tracked by the motor
        controllers; the path sampled at 100 Hz and interpolated to the stamps).
    rng : numpy.random.Generator, optional
        Unused by the noise-free kinematic paths; the dynamic mode's sensor sampling draws
        from it (default seeded with 0).

    Returns
    -------
    SkewPaths
    """
    traj = trajectory or fig3_trajectory()
    rng = rng or np.random.default_rng(0)
    bent = skewed(nominal, skews_deg)
    dur = traj.duration_s
    cmd = simulate_kinematic(nominal, traj, dur, rng, step_hz=step_hz, nominal=nominal,
                             drive="wheels")
    skw = simulate_kinematic(bent, traj, dur, rng, step_hz=step_hz, nominal=nominal,
                             drive="wheels")
    paths = {"commanded": cmd.pose, "skewed": skw.pose}
    if dynamic:
        res = simulate_run(nominal, bent, traj, dur, rng, SensorSettings(), step_hz=step_hz,
                           mode="dynamic")
        pose = res.truth_pose
        heading = np.unwrap(pose[:, 2])
        paths["skewed, dynamic"] = np.column_stack(
            [np.interp(cmd.t, res.truth_pose_t, pose[:, k]) for k in (0, 1)]
            + [np.interp(cmd.t, res.truth_pose_t, heading)])
    rates = np.diff(skw.angle, axis=0) * step_hz
    return SkewPaths(cmd.t, paths, rates, np.asarray(skews_deg, dtype=float))


def drift_against_skew(nominal: Robot, pattern_deg: ArrayLike, scales: Sequence[float],
                       trajectory: Trajectory | None = None,
                       step_hz: float = 1000.0) -> tuple[Array, Array]:
    """Final offset from the commanded end for skews ``scale * pattern_deg``.

    Parameters
    ----------
    nominal : Robot
    pattern_deg : array_like, shape (n,)
        Skew pattern, deg.
    scales : sequence of float
        Multiples of the pattern.
    trajectory : Trajectory, optional
    step_hz : float

    Returns
    -------
    max_skew_deg : ndarray, shape (S,)
        Largest absolute skew of each case, deg.
    offset_m : ndarray, shape (S,)
        Final position offset from the commanded end, m.
    """
    pattern = np.asarray(pattern_deg, dtype=float)
    skews = [s * pattern for s in scales]
    offsets = [skew_paths(nominal, a, trajectory, step_hz).final_offsets()["skewed"]
               for a in skews]
    return np.array([np.abs(a).max() for a in skews]), np.array(offsets)


# --------------------------------------------------------------------------- plots
def plot_skew_paths(sp: SkewPaths, ax: Any = None) -> Any:
    """The paths of :func:`skew_paths` in the plane (the seed's Fig. 3); returns the figure."""
    plt = pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(6, 5))
    styles = {"commanded": ("k", "--"), "skewed": ("tab:red", "-"),
              "skewed, dynamic": ("tab:purple", ":")}
    for label, pose in sp.paths.items():
        colour, ls = styles.get(label, (None, "-"))
        ax.plot(pose[:, 0], pose[:, 1], color=colour, ls=ls, lw=1.3, label=label)
    ax.plot(*sp.paths["commanded"][0, :2], "ko", ms=4)
    skews = ", ".join(f"{a:+.1f}" for a in sp.skews_deg)
    ax.set_title(f"Same wheel commands, skews ({skews}) deg", fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    return ax.figure


def plot_drift(max_skew_deg: Array, offset_m: Array) -> Any:
    """Final offset against skew size (:func:`drift_against_skew`); returns the figure."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(max_skew_deg, offset_m * 100, "o-")
    ax.set_xlabel("largest skew (deg)")
    ax.set_ylabel("final offset (cm)")
    ax.set_title("Drift at the end of the path grows with the skew", fontsize=9)
    ax.grid(alpha=0.3)
    return fig


def plot_optiodom_summary(summary: Mapping[str, Mapping[str, float]]) -> Any:
    """Bars of nominal, calibrated and Lin et al. (:meth:`RealRobotStudy.summary`)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.2))
    labels = ("nominal", "calibrated", "lin_et_al")
    colours = ("tab:red", "tab:blue", "tab:gray")
    titles = {"mean_final_position_m": "mean final position error (m)",
              "max_final_position_m": "max final position error (m)",
              "mean_final_heading_deg": "mean final heading error (deg)"}
    for ax, key in zip(axes, LIN_ET_AL, strict=True):
        ax.bar(range(3), [summary[k][key] for k in labels], color=colours)
        ax.set_xticks(range(3), ["nominal", "calibrated", "Lin et al."], fontsize=8)
        ax.set_title(titles[key], fontsize=9)
    fig.tight_layout()
    return fig


def plot_optiodom_runs(study: RealRobotStudy, runs: Sequence[int] = (0, 1, 2)) -> Any:
    """Ground truth and dead reckoning (nominal, calibrated) of some test runs."""
    plt = pyplot()
    pick = [k for k in runs if k < len(study.test)]
    fig, axes = plt.subplots(1, len(pick), figsize=(3.6 * len(pick), 3.4), squeeze=False)
    robots = {"nominal": Robot.preset("optiodom-omni3"),
              "calibrated": study.result.calibration.robot}
    for ax, k in zip(axes.ravel(), pick, strict=True):
        run = study.test[k]
        truth = None
        for (label, robot), colour in zip(robots.items(), ("tab:red", "tab:blue"), strict=True):
            _, est, truth = dead_reckon_run(run, robot)
            ax.plot(est[:, 0], est[:, 1], color=colour, lw=1, label=label)
        if truth is not None:
            ax.plot(truth[:, 0], truth[:, 1], "k-", lw=1.2, label="ground truth")
        ax.set_title(run.name, fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_normalised_errors(z: Array, names: Sequence[str]) -> Any:
    """Errors over their own reported std, one column of points per parameter.

    Parameters
    ----------
    z : ndarray, shape (seeds, P)
        ``normalised_errors`` of :func:`sim.validation.summarise`.
    names : sequence of str
        The P parameter names.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    z = np.asarray(z, dtype=float)
    ax.axhspan(-2, 2, color="0.95", label="+-2")
    ax.axhspan(-1, 1, color="0.85", label="+-1")
    for k in range(z.shape[1]):
        ax.plot(np.full(z.shape[0], k), z[:, k], "o", alpha=0.7)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(range(len(names)), names, rotation=30, fontsize=8)
    ax.set_ylabel("error / reported std")
    ax.set_title(f"Errors in units of their own reported std ({z.shape[0]} seeds)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return fig


def plot_rmse_against_bound(summary: Mapping[str, Array], names: Sequence[str],
                            rmse_range: tuple[float, float] | None = None) -> Any:
    """Per parameter: the RMSE over the Cramer-Rao bound and the mean reported std over the
    spread of the errors (both 1 for an efficient estimator that reports its own spread).

    Parameters
    ----------
    summary : mapping
        :func:`sim.validation.summarise` (``rmse_over_crb``, ``reported_over_empirical``).
    names : sequence of str
    rmse_range : (float, float), optional
        Shaded: where the RMSE over the bound of an efficient estimator falls (e.g. the 95 %
        range for the batch's number of seeds).
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 3.2))
    x = np.arange(len(names))
    if rmse_range is not None:
        ax.axhspan(*rmse_range, color="0.9", label="95 % range of RMSE / bound if efficient")
    ax.bar(x - 0.2, summary["rmse_over_crb"], 0.4, label="RMSE / Cramer-Rao bound")
    ax.bar(x + 0.2, summary["reported_over_empirical"], 0.4,
           label="reported std / spread of the errors")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, names, rotation=30, fontsize=8)
    ax.set_ylabel("ratio")
    ax.set_title("Efficiency and honesty per parameter (1 is the ideal)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_gyro_effect(cases: Sequence[FilterCase]) -> Any:
    """One panel per robot: the filter's position error with and without the gyro (each panel
    on its own scale).

    Parameters
    ----------
    cases : sequence of FilterCase
        Labelled ``"<robot>, encoders"`` and ``"<robot>, encoders + gyro"``; the legend gives
        each case's count of samples down-weighted by the slip gate.
    """
    plt = pyplot()
    robots = list(dict.fromkeys(c.label.split(", ")[0] for c in cases))
    fig, axes = plt.subplots(1, len(robots), figsize=(4.8 * len(robots), 3.4), squeeze=False)
    for ax, robot in zip(axes.ravel(), robots, strict=True):
        for c in cases:
            if c.label.split(", ")[0] != robot:
                continue
            sensors = c.label.split(", ", 1)[1]
            ax.plot(c.t - c.t[0], c.position_error_m * 1e3, lw=0.8,
                    label=f"{sensors} ({c.gated_samples} gated)")
        ax.set_title(robot, fontsize=9)
        ax.set_xlabel("time (s)")
        ax.set_ylabel("position error (mm)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_fix_zscores(z: Mapping[str, Array]) -> Any:
    """Histograms of errors over reported std per mode, against the standard normal density.

    Parameters
    ----------
    z : mapping of str to ndarray
        Per mode of :data:`sim.fix_study.MODES`, the pooled ``error / std`` of all robots and
        parameters.
    """
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    draw_normalised(ax, z, bins=16)
    ax.set_xlabel("error / reported std (clipped at +-4)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_fix_std_ratio(ratio: Mapping[str, Array], names: Sequence[str]) -> Any:
    """Per parameter: the RMS reported std and the RMS bound with the gyro over those without
    (``std_ratio`` of :func:`sim.fix_study.summarise_fixes`)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    x = np.arange(len(names))
    ax.bar(x - 0.2, ratio["gyro_over_fixes"], 0.4, label="reported std")
    ax.bar(x + 0.2, ratio["bound_gyro_over_fixes"], 0.4, label="Cramer-Rao bound")
    ax.set_xticks(x, names)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_ylabel("with gyro / without")
    ax.set_title("What the gyro takes off the uncertainty", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_fix_layouts(planned: Sequence[PlannedRun], real: Sequence[RunLog] = ()) -> Any:
    """The runs a calibration from fixes sees: planned open runs, and real runs if given.

    Parameters
    ----------
    planned : sequence of PlannedRun
        Drawn from their common start (their reference paths); the end marked.
    real : sequence of RunLog
        Ground-truth paths, each with its start (circle) and end (cross) marked.
    """
    plt = pyplot()
    panels = [("planned open runs", [(r.name, r.reference(20.0)[1]) for r in planned])]
    if real:
        panels.append(("real runs", [(r.name, r.gt_pose) for r in real]))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.0), squeeze=False)
    for ax, (title, paths) in zip(axes.ravel(), panels, strict=True):
        for _, pose in paths:
            (line,) = ax.plot(pose[:, 0], pose[:, 1], lw=0.9)
            ax.plot(*pose[0, :2], "o", color=line.get_color(), ms=5, mfc="none")
            ax.plot(*pose[-1, :2], "x", color=line.get_color(), ms=6)
        ax.set_title(f"{title}: start (o), end (x)", fontsize=9)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    return fig
