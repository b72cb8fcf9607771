"""Which parameter model the data support, and whether the fitted model fits.

Three questions after a fit, each answered by numbers that go into the calibration's ``fit``
section:

- **shared or per-wheel?** :func:`wald_test` asks whether the per-wheel fit's radius differences
  (and, when the shared alternative has no marker offset, its arm differences) are zero within
  their honest covariance: a Wald statistic against the chi^2 quantile at :data:`WALD_LEVEL`.
  The shared model with a marker offset is the per-wheel model with equal radii: a marker shift
  ``m`` changes every wheel's ``L_i cos(alpha_i)`` by ``d_i . (-m_y, m_x)`` (``d_i`` the drive
  direction), the first harmonic of the arms over the wheels, which three wheels cannot tell
  from arm differences. So the per-wheel model carries no marker offset (it would be singular),
  and its arms are those of the mocap body's origin.
- **where does the shared fit start?** :func:`shared_start` reduces the per-wheel solution to the
  shared model, the arms' first harmonic going into the marker offset.
- **does the chosen model fit?** :func:`misfit_check` compares the share of data the robust loss
  set aside with what Gaussian noise would give (:func:`expected_outlier_share`) and the variance
  factor with what the noise model allows. A wrong model must not pass as outliers: a misfit is
  named in words, and the standard deviations are inflated by a sandwich covariance over
  independent clusters (runs with :data:`~calib.estimate.consistency.MIN_CLUSTER_RUNS` runs or
  more, else :func:`block_inflation` over time blocks of :data:`BLOCK_S`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from calib.estimate.consistency import MIN_CLUSTER_RUNS, cluster_inflation
from calib.estimate.distributions import chi2_ppf, chi2_sf
from calib.estimate.graph import run_scores
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import Layout, RunData
from calib.estimate.residuals import base_poses
from calib.estimate.solution import Solution
from calib.types import Array, EstimatorName

__all__ = [
    "BLOCK_S",
    "WALD_LEVEL",
    "Misfit",
    "ModelTest",
    "block_inflation",
    "expected_outlier_share",
    "misfit_check",
    "shared_start",
    "wald_test",
]

#: Level of the Wald test: the shared model is rejected above the chi^2 quantile at this level
#: (13.8 for 2 degrees of freedom, 18.5 for 4).
WALD_LEVEL = 0.999

#: Length of the time blocks of :func:`block_inflation` (s); shorter when a log has fewer than
#: :data:`MIN_BLOCKS` of them.
BLOCK_S = 10.0
#: Fewest time blocks of :func:`block_inflation`.
MIN_BLOCKS = 12

#: How many binomial standard deviations above its expectation the set-aside share may lie.
OUTLIER_SIGMAS = 3.0
#: Least relative excess of the variance factor over its reference called a misfit (when that
#: exceeds three of its own standard deviations ``sqrt(2 / dof)``): the noise model is a model
#: too.
VARIANCE_FACTOR_SLACK = 0.1


@dataclass(frozen=True)
class ModelTest:
    """The Wald test of the shared model against the per-wheel fit.

    Attributes
    ----------
    statistic : float
        ``d^T S^-1 d`` of the tested contrasts ``d`` with covariance ``S``.
    dof : int
        Number of contrasts.
    threshold : float
        chi^2 quantile at :data:`WALD_LEVEL` for ``dof``.
    tested : str
        What the contrasts are, in words.
    """

    statistic: float
    dof: int
    threshold: float
    tested: str

    @property
    def rejects_shared(self) -> bool:
        """True when the data say the wheels differ."""
        return self.statistic > self.threshold

    def record(self) -> dict[str, Any]:
        """The entries of the ``fit.model_selection`` section."""
        return {"test": "wald", "tested": self.tested, "statistic": self.statistic,
                "dof": self.dof, "level": WALD_LEVEL, "threshold": self.threshold}


def _harmonic(layout: Layout, p: Array, beta: Array) -> Array:
    """How a marker shift ``(x_m, y_m)`` moves the arms, shape (n, 2) (m of arm per m)."""
    alpha, _, _ = layout.model.expand(p[: layout.n_model])
    d = beta - alpha
    # L_i cos(alpha_i) - d_i . (-y_m, x_m) is what the poses of the marker see.
    return np.column_stack([-np.sin(d), np.cos(d)]) / np.cos(alpha)[:, None]


def contrasts(layout: Layout, p: Array, beta: Array, marker: bool) -> tuple[Array, str]:
    """Rows of the linear constraints that make the per-wheel model shared, shape (k, P).

    Parameters
    ----------
    layout : Layout
        Of the per-wheel fit.
    p : ndarray, shape (P,)
        The per-wheel estimate.
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    marker : bool
        Whether the shared alternative estimates a marker offset: then the arm differences
        along the first harmonic are not tested (for three wheels, none are).

    Returns
    -------
    rows : ndarray, shape (k, P)
    tested : str
    """
    n = layout.model.n_wheels
    names = layout.names
    idx_r = [names.index(f"radius_{i + 1}") for i in range(n)]
    idx_l = [names.index(f"arm_{i + 1}") for i in range(n)]
    diff = np.zeros((n - 1, n))
    diff[:, 0] = 1.0
    diff[np.arange(n - 1), np.arange(1, n)] = -1.0
    rows = []
    for d in diff:
        row = np.zeros(layout.size)
        row[idx_r] = d
        rows.append(row)
    # Arm contrasts: the complement of span{1, first harmonic} (without a marker: of span{1}).
    span = np.ones((n, 1))
    if marker:
        span = np.column_stack([span, _harmonic(layout, p, beta)])
    u, s, _ = np.linalg.svd(span, full_matrices=True)
    rank = int(np.sum(s > 1e-9 * s[0]))
    for c in u[:, rank:].T:
        row = np.zeros(layout.size)
        row[idx_l] = c
        rows.append(row)
    arms = len(rows) - (n - 1)
    tested = "radius differences" + (" and arm differences" if arms else "")
    return np.array(rows), tested


def wald_test(sol: Solution, layout: Layout, beta: Array, marker: bool,
              covariance: Array | None = None) -> ModelTest:
    """Wald test of equal radii (and arms) on a per-wheel solution.

    Parameters
    ----------
    sol : Solution
        The per-wheel fit (no marker offset).
    layout : Layout
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    marker : bool
        Whether the shared alternative estimates a marker offset (:func:`contrasts`).
    covariance : ndarray, shape (P, P), optional
        Honest covariance of ``sol.p`` (default ``sol.covariance``).
    """
    cov = sol.covariance if covariance is None else covariance
    a, tested = contrasts(layout, sol.p, beta, marker)
    d = a @ sol.p
    s = a @ cov @ a.T
    stat = float(d @ np.linalg.lstsq(s, d, rcond=None)[0])
    dof = a.shape[0]
    return ModelTest(stat, dof, float(chi2_ppf(WALD_LEVEL, dof)), tested)


def shared_start(sol: Solution, layout_pw: Layout, layout_sh: Layout, beta: Array) -> Array:
    """The shared model's start from a per-wheel solution, shape (P_shared,).

    Skews are kept, the radius is the mean radius; with a marker offset the arms are split into
    their mean and first harmonic (the marker shift, :func:`contrasts`) by least squares, else
    the arm is their mean. Clock offsets are carried over.
    """
    alpha, radius, arm = layout_pw.model.expand(sol.p[: layout_pw.n_model])
    p = np.zeros(layout_sh.size)
    if layout_sh.marker:
        a = np.column_stack([np.ones(arm.size), _harmonic(layout_pw, sol.p, beta)])
        coef = np.linalg.lstsq(a, arm, rcond=None)[0]
        arm_s = np.full(arm.size, coef[0])
        p[layout_sh.marker_slice] = coef[1:]
    else:
        arm_s = np.full(arm.size, float(np.mean(arm)))
    p[: layout_sh.n_model] = layout_sh.model.reduce(alpha, radius, arm_s)
    for k in range(layout_sh.clock_runs):
        i, j = layout_sh.clock_index(k), layout_pw.clock_index(k)
        if i is not None and j is not None:
            p[i] = sol.p[j]
    tail = layout_pw.n_gyro  # the gyro's scale error and biases close both vectors
    if tail and layout_sh.n_gyro == tail:
        p[-tail:] = sol.p[-tail:]
    return p


def _blocks(runs: Sequence[RunData], poses: Sequence[Array]
            ) -> tuple[list[RunData], list[Array]]:
    """The runs cut into time blocks of about :data:`BLOCK_S` (at least :data:`MIN_BLOCKS`)."""
    total = sum(float(r.gt_t[-1] - r.gt_t[0]) for r in runs)
    length = min(BLOCK_S, total / MIN_BLOCKS)
    out_runs, out_poses = [], []
    for run, x in zip(runs, poses, strict=True):
        if run.knot_t.size:  # pose fixes with a gyro: too few fixes to cut into blocks
            continue
        idx = np.floor((run.gt_t - run.gt_t[0]) / length).astype(int)
        for j in np.unique(idx):
            sel = idx == j
            if sel.sum() < 3:
                continue
            out_runs.append(replace(run, name=f"{run.name}#{j}", gt_t=run.gt_t[sel],
                                    gt_pose=run.gt_pose[sel]))
            out_poses.append(np.asarray(x)[sel])
    return out_runs, out_poses


def block_inflation(sol: Solution, runs: Sequence[RunData], layout: Layout, beta: Array,
                    options: EstimationOptions, covariance: Array | None = None) -> Array:
    """Per-parameter std inflation (>= 1) from the scatter of the scores over time blocks.

    The runs are cut into blocks of :data:`BLOCK_S` seconds, treated as independent clusters by
    :func:`calib.estimate.consistency.cluster_inflation` at the solution (the graph's robustly
    weighted linearisation, each block's poses eliminated). Errors correlated over less than a
    block (slip, a misfit that varies with the motion) show in the scatter.

    Parameters
    ----------
    sol : Solution
        Its ``extra["poses"]`` (one (M_k, 3) array per run) when the back end has them, else the
        base poses implied by the mocap are used.
    runs : sequence of RunData
    layout : Layout
    beta : ndarray, shape (n,)
        Nominal drive directions, rad.
    options : EstimationOptions
        Noise model, robust threshold and loss of the fit.
    covariance : ndarray, shape (P, P), optional
        The covariance to inflate (default ``sol.covariance``).

    Returns
    -------
    ndarray, shape (P,)
    """
    cov = sol.covariance if covariance is None else covariance
    poses = sol.extra.get("poses")
    if poses is None or len(poses) != len(runs):
        poses = [base_poses(r, layout, sol.p)[0] for r in runs]
    b_runs, b_poses = _blocks(runs, poses)
    if len(b_runs) < 2:
        return np.ones(sol.p.size)
    infos, scores = run_scores(b_runs, layout, sol.p, b_poses, beta, options)
    scores = scores - scores.mean(axis=0)
    return cluster_inflation(infos, scores, cov)


def expected_outlier_share(estimator: EstimatorName, robust_k: float) -> float:
    """Share of factors beyond the robust threshold for Gaussian data that fit the model.

    ``graph`` counts a factor (a 3-vector of whitened residuals) when its norm exceeds ``k``:
    ``P(chi^2_3 > k^2)`` (2.93 % at ``k = 3``); ``lsq`` and ``windowed`` count residual
    components: ``P(chi^2_1 > k^2)`` (0.27 %).
    """
    if not np.isfinite(robust_k):
        return 0.0
    return float(chi2_sf(robust_k**2, 3 if estimator == "graph" else 1))


def _n_counted(estimator: EstimatorName, runs: Sequence[RunData], sol: Solution) -> int:
    """How many factors (graph) or residual components (lsq, windowed) the share is over."""
    n_factors = sol.extra.get("n_factors")
    if n_factors is None:
        n_factors = sum(2 * r.gt_t.size - 1 for r in runs)
    return int(n_factors) if estimator == "graph" else 3 * int(n_factors)


@dataclass(frozen=True)
class Misfit:
    """Whether the fitted model explains the data as the noise model says it should.

    Attributes
    ----------
    flagged : bool
    reasons : tuple of str
        Why, in words (empty when not flagged).
    outlier_share, outlier_bound : float
        Share of factors the robust loss set aside, and the most Gaussian noise gives
        (``n p0 + 3 sqrt(n p0)`` over ``n``).
    variance_factor, variance_bound : float
    inflation : ndarray, shape (P,)
        Std inflation applied for the misfit (ones when not flagged).
    clusters : str
        What the inflation's clusters were (``runs`` or ``time blocks of ... s``).
    """

    flagged: bool
    reasons: tuple[str, ...]
    outlier_share: float
    outlier_bound: float
    variance_factor: float
    variance_bound: float
    inflation: Array = field(default_factory=lambda: np.ones(0))
    clusters: str = ""

    def record(self, names: Sequence[str]) -> dict[str, Any]:
        """The entries of the ``fit.misfit`` section."""
        out: dict[str, Any] = {
            "flagged": self.flagged, "outlier_share": self.outlier_share,
            "outlier_bound": self.outlier_bound, "variance_factor": self.variance_factor,
            "variance_bound": self.variance_bound, "reasons": list(self.reasons)}
        if self.flagged:
            out["clusters"] = self.clusters
            out["std_inflation"] = dict(zip(names, map(float, self.inflation), strict=True))
        return out

    def sentence(self) -> str:
        """One line for stderr and the fit notes."""
        if not self.flagged:
            return "the model fits the data within the noise model"
        infl = float(np.max(self.inflation)) if self.inflation.size else 1.0
        how = (f"std inflated by up to {infl:.1f}x from the scatter over {self.clusters}"
               if self.clusters else f"too few runs ({MIN_CLUSTER_RUNS} needed) to inflate the "
               "std from their scatter")
        return ("the model does not fit the data as the noise model says it should ("
                + "; ".join(self.reasons) + f"): {how}")


def misfit_check(sol: Solution, runs: Sequence[RunData], estimator: EstimatorName,
                 robust_k: float, dof: int, reference_vf: float = 1.0) -> Misfit:
    """Flag a fit whose set-aside share or variance factor exceeds what the noise allows.

    The variance factor is compared with ``reference_vf`` (1, or the per-wheel fit's at the
    same noise levels when the shared model was fitted from it) times
    ``1 + max(3 sqrt(2 / dof), VARIANCE_FACTOR_SLACK)``.

    Parameters
    ----------
    sol : Solution
    runs : sequence of RunData
    estimator : {"graph", "lsq", "windowed"}
    robust_k : float
        The robust threshold (sigmas).
    dof : int
        Degrees of freedom of the variance factor (residuals minus unknowns).
    reference_vf : float
        What the variance factor would be with the right model (see above).

    Returns
    -------
    Misfit
        Not yet inflated (:attr:`Misfit.inflation` empty); the caller adds it.
    """
    p0 = expected_outlier_share(estimator, robust_k)
    n = max(_n_counted(estimator, runs, sol), 1)
    bound = (n * p0 + OUTLIER_SIGMAS * np.sqrt(n * p0)) / n
    vf = float(sol.variance_factor)
    ref = max(float(reference_vf), 1e-12)
    vf_bound = ref * (1.0 + max(3.0 * np.sqrt(2.0 / max(dof, 1)), VARIANCE_FACTOR_SLACK))
    reasons = []
    if np.isfinite(robust_k) and sol.outlier_fraction > bound:
        reasons.append(f"the robust loss set aside {100 * sol.outlier_fraction:.1f} % of the "
                       f"data where Gaussian noise gives at most {100 * bound:.1f} %")
    if vf > vf_bound:
        ref_text = "" if ref == 1.0 else f" (the per-wheel fit's {ref:.2f} at these levels)"
        reasons.append(f"variance factor {vf:.2f}, above the {vf_bound:.2f} the noise "
                       f"model allows{ref_text}")
    return Misfit(bool(reasons), tuple(reasons), float(sol.outlier_fraction), float(bound), vf,
                  float(vf_bound))
