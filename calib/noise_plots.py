"""The noise study as a figure: does the calibration's noise model fit its wheels?

:func:`plot_noise_study` draws the views of :class:`calib.estimate.noise_study.NoiseStudy`, one
row per wheel, with the data as points and the noise model's prediction as a line over them:

1. the residual std against the wheel's motion per mocap interval (rad against rad): flat for
   additive noise (wheel walk, mocap), rising in proportion for slip;
2. the variance of the accumulated residual against the horizon (rad^2 against s, log-log):
   flat for the mocap's noise (it telescopes to the horizon's ends), linear for a random walk;
3. the autocorrelation of the per-interval residuals against the lag (s): about -1/2 at the
   first lag where the mocap's differenced noise dominates, zero for white wheel noise;

and a fourth, small panel: the run-to-run standard deviation of each wheel's scale error (%),
data against model. :func:`calibration_noise_study` computes the study of a
:class:`calib.estimate.CalibrationResult` (none with pose fixes), and :func:`noise_items` turns
it into the calibration report's figure and sentences (:func:`calib.report.write_report`).

The figure is a bare :class:`matplotlib.figure.Figure` (no pyplot state): a notebook shows it
with ``display(fig)``, the report saves it with :func:`calib.report.save_png`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from calib.estimate.noise import NoiseModel, describe_noise
from calib.estimate.noise_study import NoiseStudy, noise_study, wheel_residuals
from calib.html import Figure as PageFigure
from calib.html import Item, Text
from calib.robot import NoiseRecord

if TYPE_CHECKING:
    from calib.estimate.api import CalibrationResult

__all__ = [
    "FIXES_NOTE",
    "NOISE_FIGURE",
    "VIEW_TESTS",
    "calibration_noise_study",
    "noise_items",
    "noise_model_of",
    "plot_noise_study",
]

#: File name of the noise study's figure in a report folder.
NOISE_FIGURE = "noise_study.png"

#: What each view tests, one sentence each (the report's text under the figure).
VIEW_TESTS = (
    "Residual std against wheel motion: flat means additive noise (wheel walk, mocap), a rise "
    "in proportion to the motion means relative slip.",
    "Variance of the accumulated residual against the horizon (log-log): flat where the mocap's "
    "noise dominates (it telescopes to the horizon's two ends), growing linearly with the "
    "horizon for a random walk of the wheel angle; faster than linear means errors correlated "
    "in time that the model does not have.",
    "Autocorrelation against the lag: near -1/2 at the first lag where the mocap's noise "
    "dominates (consecutive intervals share a mocap pose), zero beyond it for white wheel noise.",
    "Run-to-run scale scatter: the standard deviation over runs of each wheel's scale error "
    "(the per-run regression of its residual on its motion), which white noise keeps small.",
)

#: The report's note in place of the figure when the ground truth is pose fixes.
FIXES_NOTE = ("Noise study: not drawn, the ground truth is pose fixes (a few poses a run leave "
              "no residual per mocap interval to study).")

_DATA: dict[str, Any] = {"marker": "o", "ls": "none", "ms": 3.5, "color": "tab:blue",
                         "label": "data"}
_MODEL: dict[str, Any] = {"ls": "-", "lw": 1.4, "color": "tab:orange", "label": "noise model"}


def noise_model_of(record: NoiseRecord | None, base: NoiseModel | None = None) -> NoiseModel:
    """The :class:`NoiseModel` of a calibration file's ``noise`` section.

    Parameters
    ----------
    record : NoiseRecord or None
        The section (slip per 1 ms step, walk in rad/sqrt(s), mocap in mm and deg); values that
        are None keep ``base``'s.
    base : NoiseModel, optional
        Default :class:`NoiseModel` ``()`` (its slip correlation time, 1 ms, is the section's).

    Returns
    -------
    NoiseModel
    """
    out = base or NoiseModel()
    if record is None:
        return out
    return NoiseModel(
        sigma_pos_m=out.sigma_pos_m if record.mocap_sigma_mm is None
        else record.mocap_sigma_mm * 1e-3,
        sigma_yaw_deg=out.sigma_yaw_deg if record.mocap_sigma_deg is None
        else record.mocap_sigma_deg,
        slip_sigma=out.slip_sigma if record.slip is None else record.slip,
        slip_tau_s=out.slip_tau_s, gyro_sigma_radps=out.gyro_sigma_radps,
        wheel_walk=out.wheel_walk if record.wheel_walk is None else record.wheel_walk)


def calibration_noise_study(result: CalibrationResult, seed: int = 0,
                            draws: int = 4) -> NoiseStudy | None:
    """The noise study of a calibration at its fitted values and its ``noise`` section.

    Parameters
    ----------
    result : CalibrationResult
        From :func:`calib.estimate.calibrate`.
    seed : int
        Seed of the model draws.
    draws : int
        Model draws averaged for the prediction.

    Returns
    -------
    NoiseStudy or None
        None when the ground truth is pose fixes (no residual per mocap interval).
    """
    if any(r.fixes for r in result.runs):
        return None
    res = wheel_residuals(result.runs, result.layout, result.solution.p,
                          result.calibration.robot.beta)
    return noise_study(res, noise_model_of(result.calibration.noise), seed, draws)


def _positive(values: Any) -> Any:
    """``values`` with non-positive entries as NaN (for log axes)."""
    v = np.asarray(values, dtype=float)
    return np.where(v > 0, v, np.nan)


def plot_noise_study(study: NoiseStudy, wheel_names: Sequence[str] | None = None,
                     title: str | None = None) -> Any:
    """The noise study's figure: the three views per wheel and the run-to-run scale panel.

    Parameters
    ----------
    study : NoiseStudy
    wheel_names : sequence of str, optional
        One per wheel (default ``wheel 1``, ...).
    title : str, optional
        Default: the noise model's levels (:func:`calib.estimate.noise.describe_noise`).

    Returns
    -------
    matplotlib.figure.Figure
        ``n`` rows (wheels) of three panels (motion, horizon, autocorrelation) and a narrow
        fourth column with the scale panel; ``fig.axes`` in that order, the scale panel last.
    """
    from matplotlib.figure import Figure

    n = study.motion.shape[1]
    names = list(wheel_names) if wheel_names is not None else [f"wheel {j + 1}"
                                                               for j in range(n)]
    # A fixed grid: constrained layout would double the drawing time of the log axes.
    fig = Figure(figsize=(13.0, 2.6 * n + 0.9))
    grid = fig.add_gridspec(n, 4, width_ratios=(1.0, 1.0, 1.0, 0.55), left=0.07, right=0.99,
                            bottom=0.1 if n < 3 else 0.07, top=0.93, wspace=0.3, hspace=0.25)
    lag = slice(1, None)  # lag 0 is 1 by definition
    for j in range(n):
        ax = fig.add_subplot(grid[j, 0])
        ax.plot(study.motion[:, j], study.motion_std[:, j], **_DATA)
        ax.plot(study.motion[:, j], study.motion_std_model[:, j], **_MODEL)
        ax.set_ylim(bottom=0.0)
        ax.set_ylabel(f"{names[j]}\nresidual std (rad)")
        if j == n - 1:
            ax.set_xlabel("|wheel angle increment| per mocap interval (rad)")
        if j == 0:
            ax.set_title("std against wheel motion", fontsize=10)
            ax.legend(fontsize=8, loc="lower right")

        ax = fig.add_subplot(grid[j, 1])
        ax.loglog(study.horizon_s, _positive(study.horizon_var[:, j]), **_DATA)
        ax.loglog(study.horizon_s, _positive(study.horizon_var_model[:, j]), **_MODEL)
        ax.set_ylabel("variance (rad^2)")
        if j == n - 1:
            ax.set_xlabel("horizon (s)")
        if j == 0:
            ax.set_title("accumulated residual variance against horizon", fontsize=10)

        ax = fig.add_subplot(grid[j, 2])
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.axhline(-0.5, color="0.6", lw=0.8, ls=":")
        ax.plot(study.lags_s[lag], study.acf[lag, j], **_DATA)
        ax.plot(study.lags_s[lag], study.acf_model[lag, j], **_MODEL)
        ax.set_ylim(min(-0.6, float(np.nanmin(study.acf[lag, j])) - 0.05),
                    max(0.3, float(np.nanmax(study.acf[lag, j])) + 0.05))
        ax.set_ylabel("autocorrelation")
        if j == n - 1:
            ax.set_xlabel("lag (s)")
        if j == 0:
            ax.set_title("autocorrelation (dotted: -1/2)", fontsize=10)

    ax = fig.add_subplot(grid[:, 3])
    x = np.arange(n)
    ax.plot(x, 100.0 * study.run_scale_sd, **_DATA)
    ax.plot(x, 100.0 * study.run_scale_sd_model, **{**_MODEL, "marker": "_", "ms": 14,
                                                    "ls": "none", "mew": 2})
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_xlim(-0.6, n - 0.4)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel("run-to-run sd of wheel scale error (%)")
    ax.set_title("scale scatter over runs", fontsize=10)
    if not np.any(study.run_scale_sd > 0):
        ax.text(0.5, 0.5, "one run:\nno scatter", transform=ax.transAxes, ha="center",
                va="center", fontsize=9, color="0.4")
    fig.suptitle(title if title is not None else
                 f"Noise study, window {study.window_s * 1e3:.3g} ms; model: "
                 f"{describe_noise(study.noise)}", fontsize=9)
    return fig


def noise_items(folder: str | Path, study: NoiseStudy | str,
                wheel_names: Sequence[str] | None = None) -> list[Item]:
    """The report's noise-study items, its figure written into ``folder``.

    Parameters
    ----------
    folder : str or Path
        The report folder (existing).
    study : NoiseStudy or str
        The study, or why there is none (a note shown in its place, e.g. :data:`FIXES_NOTE`).
    wheel_names : sequence of str, optional

    Returns
    -------
    list of calib.html.Item
        The figure (:data:`NOISE_FIGURE`) and one sentence per view (:data:`VIEW_TESTS`), or
        the note alone.
    """
    if isinstance(study, str):
        return [Text(study)]
    from calib.report import save_png

    save_png(plot_noise_study(study, wheel_names), Path(folder) / NOISE_FIGURE,
             bbox_inches="tight")
    caption = ("Noise study: the calibration's wheel-angle residuals per mocap interval "
               "(points) against draws from its noise model at the same motion (lines), one "
               "row per wheel.")
    return [PageFigure(NOISE_FIGURE, caption), *(Text(s) for s in VIEW_TESTS)]
