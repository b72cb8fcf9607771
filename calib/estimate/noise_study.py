"""The noise study: do the calibration's residuals look like its noise model says?

Per mocap interval (window) ``w`` of a run, the wheel-angle residual of each wheel is the angle
its encoder measured minus the angle the calibrated model needs for the mocap's relative pose:
``r_w = Phi_w - W(p) log(between(X_a, X_b))`` (rad, shape (W, n); ``W(p)`` the wheel matrix,
``X`` the mocap's base poses). Three views of ``r`` say which noise terms a robot has:

* **std against wheel motion** (binned by ``|Phi_w|``): flat for an additive error (walk,
  mocap), rising in proportion for slip;
* **variance of the accumulated residual against the horizon** (an Allan-style curve, sums of
  ``h`` consecutive windows): constant for the mocap and the quantisation (their errors
  telescope to the horizon's two ends), linear for a random walk of the wheel angle;
* **autocorrelation over lags**: -1/2 at lag 1 for the mocap's differenced noise, zero for
  white wheel increments, positive for errors correlated in time.

Each statistic is computed on the data and on residuals drawn from the noise model
(:class:`calib.estimate.noise.NoiseModel`) through the same linearised maps at the same
motion: the model's prediction, whatever mixture of terms it holds, without a formula per
term. The plots are in :mod:`calib.report` and ``notebooks/noise_study.ipynb``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calib import kinematics, se2
from calib.estimate.noise import NoiseModel
from calib.estimate.problem import Layout, RunData
from calib.estimate.residuals import base_poses
from calib.types import Array, IntArray

__all__ = ["NoiseStudy", "RunResiduals", "noise_study", "wheel_residuals"]

#: Horizons of the accumulated-residual curve, in mocap intervals (about 0.04-10 s at 25 Hz).
HORIZONS = (1, 2, 3, 5, 8, 12, 20, 30, 50, 80, 125, 200, 250)
#: Lags of the autocorrelation, in mocap intervals.
LAGS = 10
#: Bins of the std-against-motion view (quantiles of ``|Phi_w|``).
MOTION_BINS = 8


@dataclass(frozen=True)
class RunResiduals:
    """One run's wheel-angle residuals per mocap interval and the maps of its noise.

    Attributes
    ----------
    name : str
    dt : ndarray, shape (W,)
        Window lengths, s.
    phi : ndarray, shape (W, n)
        Measured wheel angle increments, rad.
    r : ndarray, shape (W, n)
        Residuals ``Phi - W(p) log(between(X_a, X_b))``, rad.
    inc_phi : ndarray, shape (N, n)
        Encoder increments on the grid, rad (for drawing model residuals).
    inc_dt : ndarray, shape (N,)
    inc_win : ndarray of int, shape (N,)
        Window of each increment.
    mocap_map : ndarray, shape (W, n, 6)
        ``d r_w / d (e_a, e_b)``: the residuals' response to the errors of the two mocap poses.
    ticks_per_rev : float
    """

    name: str
    dt: Array
    phi: Array
    r: Array
    inc_phi: Array
    inc_dt: Array
    inc_win: IntArray
    mocap_map: Array
    ticks_per_rev: float


def wheel_residuals(runs: Sequence[RunData], layout: Layout, p: Array,
                    beta: Array) -> list[RunResiduals]:
    """Wheel-angle residuals of every run at the calibration ``p`` (module docstring).

    Parameters
    ----------
    runs : sequence of RunData
        Runs with dense ground truth (no knots).
    layout : Layout
    p : ndarray, shape (P,)
        The fitted full vector.
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    """
    alpha, radius, arm = layout.model.expand(p[: layout.n_model])
    wm = kinematics.wheel_matrix(beta, alpha, radius, arm)  # (n, 3): wheel rates from twist
    out = []
    for k, run in enumerate(runs):
        g = run.grid(layout.clock(p, k))
        x, _ = base_poses(run, layout, p)
        n_win = x.shape[0] - 1
        phi = np.zeros((n_win, g.phi.shape[1]))
        np.add.at(phi, g.win, g.phi)
        rel = se2.between(x[:-1], x[1:])
        xi = se2.log(rel)
        r = phi - xi @ wm.T
        ja, jb = se2.between_jacobian(x[:-1], x[1:])
        dlog = se2.log_jacobian(rel)
        m = np.concatenate([wm @ dlog @ ja, wm @ dlog @ jb], axis=2)  # (W, n, 6)
        dt = np.diff(run.gt_t)
        out.append(RunResiduals(run.name, dt, phi, r, g.phi, g.dt, g.win, -m,
                                run.ticks_per_rev))
    return out


def _model_draw(res: RunResiduals, noise: NoiseModel, rng: np.random.Generator) -> Array:
    """Residuals of one run drawn from ``noise`` at the run's motion, shape (W, n)."""
    n_win, n = res.r.shape
    q = 2.0 * np.pi / res.ticks_per_rev
    frac = np.clip(noise.slip_tau_s / np.maximum(res.inc_dt, 1e-9), 0.0, 1.0)
    inc = (noise.slip_sigma * np.sqrt(frac)[:, None] * res.inc_phi
           * rng.standard_normal(res.inc_phi.shape))
    inc += noise.wheel_walk * np.sqrt(res.inc_dt)[:, None] * rng.standard_normal(inc.shape)
    # Quantisation: floor-quantised counts at the grid's stamps, differenced.
    count = rng.uniform(-0.5 * q, 0.5 * q, (inc.shape[0] + 1, n))
    inc += np.diff(count, axis=0)
    wheel = np.zeros((n_win, n))
    np.add.at(wheel, res.inc_win, inc)
    e = rng.standard_normal((n_win + 1, 3)) * noise.mocap_sigmas()[None, :]
    both = np.concatenate([e[:-1], e[1:]], axis=1)  # (W, 6)
    return wheel + np.einsum("wnk,wk->wn", res.mocap_map, both)


def _motion_view(phi: Array, r: Array, edges: Array) -> tuple[Array, Array]:
    """Per bin of ``|phi|``: centre (rad) and residual std (rad), shape (B, n) each."""
    n = phi.shape[1]
    nb = edges.shape[0] - 1
    centre = np.full((nb, n), np.nan)
    std = np.full((nb, n), np.nan)
    for j in range(n):
        a = np.abs(phi[:, j])
        idx = np.clip(np.searchsorted(edges[:, j], a, side="right") - 1, 0, edges.shape[0] - 2)
        for b in range(nb):
            sel = idx == b
            if sel.sum() >= 10:
                centre[b, j] = float(np.median(a[sel]))
                std[b, j] = float(np.sqrt(np.mean(r[sel, j] ** 2)))
    return centre, std


def _horizon_view(rs: Sequence[Array], horizons: Sequence[int]) -> Array:
    """Variance of sums of ``h`` consecutive windows (non-overlapping), rad^2, shape (H, n)."""
    out = np.full((len(horizons), rs[0].shape[1]), np.nan)
    for i, h in enumerate(horizons):
        sums = [r[: (r.shape[0] // h) * h].reshape(-1, h, r.shape[1]).sum(axis=1) for r in rs
                if r.shape[0] >= 2 * h]
        if sums:
            s = np.concatenate(sums)
            if s.shape[0] >= 8:
                out[i] = np.mean(s**2, axis=0)
    return out


def _acf(rs: Sequence[Array], lags: int) -> Array:
    """Autocorrelation of the per-window residuals, lags 0..``lags``, shape (L+1, n)."""
    n = rs[0].shape[1]
    num = np.zeros((lags + 1, n))
    den = np.zeros(n)
    for r in rs:
        den += np.sum(r**2, axis=0)
        for lag in range(lags + 1):
            num[lag] += np.sum(r[: r.shape[0] - lag] * r[lag:], axis=0)
    return num / np.maximum(den, 1e-300)[None, :]


@dataclass(frozen=True)
class NoiseStudy:
    """The three views on the data and as the noise model predicts them.

    Attributes
    ----------
    noise : NoiseModel
        The model the prediction comes from.
    window_s : float
        Median mocap interval, s.
    motion : ndarray, shape (B, n)
        Median ``|Phi_w|`` per bin, rad.
    motion_std, motion_std_model : ndarray, shape (B, n)
        Residual std per bin, rad: data and model.
    horizon_s : ndarray, shape (H,)
        Horizons, s.
    horizon_var, horizon_var_model : ndarray, shape (H, n)
        Variance of the accumulated residual, rad^2: data and model.
    lags_s : ndarray, shape (L+1,)
    acf, acf_model : ndarray, shape (L+1, n)
        Autocorrelation of the per-window residuals: data and model.
    run_scale_sd, run_scale_sd_model : ndarray, shape (n,)
        Standard deviation over runs of each wheel's scale error (the regression of the
        residual on the wheel's motion per run, relative): data and model (0 with one run).
    """

    noise: NoiseModel
    window_s: float
    motion: Array
    motion_std: Array
    motion_std_model: Array
    horizon_s: Array
    horizon_var: Array
    horizon_var_model: Array
    lags_s: Array
    acf: Array
    acf_model: Array
    run_scale_sd: Array
    run_scale_sd_model: Array

    def horizon_ratio(self) -> Array:
        """Data over model variance of the accumulated residual, shape (H, n)."""
        return self.horizon_var / self.horizon_var_model


def _run_scales(res: Sequence[RunResiduals], rs: Sequence[Array]) -> Array:
    """Each run's relative scale error per wheel, shape (K, n)."""
    return np.array([np.sum(r * x.phi, axis=0) / np.maximum(np.sum(x.phi**2, axis=0), 1e-300)
                     for x, r in zip(res, rs, strict=True)])


def noise_study(res: Sequence[RunResiduals], noise: NoiseModel, seed: int = 0,
                draws: int = 4) -> NoiseStudy:
    """Compute the three views on the residuals and on ``draws`` draws from ``noise``.

    Parameters
    ----------
    res : sequence of RunResiduals
        From :func:`wheel_residuals`.
    noise : NoiseModel
        The noise model to compare with (the calibration's estimated one).
    seed : int
        Seed of the model draws.
    draws : int
        Model draws averaged for the prediction.
    """
    rng = np.random.default_rng(seed)
    rs = [x.r for x in res]
    phi = np.concatenate([x.phi for x in res])
    r_all = np.concatenate(rs)
    qs = np.linspace(0.0, 1.0, MOTION_BINS + 1)
    edges = np.quantile(np.abs(phi), qs, axis=0)
    edges[-1] += 1e-12
    window = float(np.median(np.concatenate([x.dt for x in res])))
    longest = max(r.shape[0] for r in rs)
    horizons = [h for h in HORIZONS if 2 * h <= longest]
    centre, std = _motion_view(phi, r_all, edges)
    hv = _horizon_view(rs, horizons)
    acf = _acf(rs, LAGS)
    std_m, hv_m, acf_m, sc_m = [], [], [], []
    for _ in range(draws):
        ms = [_model_draw(x, noise, rng) for x in res]
        std_m.append(_motion_view(phi, np.concatenate(ms), edges)[1] ** 2)
        hv_m.append(_horizon_view(ms, horizons))
        acf_m.append(_acf(ms, LAGS))
        sc_m.append(_run_scales(res, ms))
    sc = _run_scales(res, rs)
    k = len(res)
    sd: Array = np.std(sc, axis=0, ddof=1) if k > 1 else np.zeros(phi.shape[1])
    sd_m = (np.sqrt(np.mean([np.var(s, axis=0, ddof=1) for s in sc_m], axis=0)) if k > 1
            else np.zeros(phi.shape[1]))
    return NoiseStudy(noise, window, centre, std, np.sqrt(np.mean(std_m, axis=0)),
                      np.asarray(horizons, float) * window, hv, np.mean(hv_m, axis=0),
                      np.arange(LAGS + 1, dtype=np.float64) * window, acf,
                      np.asarray(np.mean(acf_m, axis=0), dtype=np.float64), sd, sd_m)
