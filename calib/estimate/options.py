"""What to estimate (:class:`EstimationOptions`) and how the solvers run (:class:`SolverParams`).

The statistical choices (model, noise, robust loss, windows, run check) are options; the numerical
settings every back end's optimiser reads (iteration limit, damping, tolerances) are one frozen
:class:`SolverParams`, as symforce keeps them in ``Optimizer.Params``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from calib.errors import InputError
from calib.estimate.noise import NoiseModel
from calib.types import LOSS_NAMES, MODEL_CHOICES, LossName, ModelChoice

__all__ = ["MIN_GYRO_STEP_S", "EstimationOptions", "SolverParams"]

#: Shortest spacing of the gyro's pose variables (knots), s: a 1 kHz gyro's sample interval.
#: Closer knots add variables but no information, and their number (the run's length over the
#: step) sets the memory of the fit (:data:`calib.estimate.problem.BYTES_PER_KNOT`).
MIN_GYRO_STEP_S = 1e-3


@dataclass(frozen=True)
class SolverParams:
    """Numerical settings of the back ends' optimisers.

    An *iteration* is one trial step: one solve of the (damped) linearised system and one cost
    evaluation at the new point, whether the step is accepted or not. Every back end counts
    them the same way, over all its passes and loss phases together
    (:attr:`calib.estimate.solution.Solution.iterations`).

    Attributes
    ----------
    max_iterations : int
        Most iterations in total; reaching it gives status ``max-iterations``.
    max_passes : int
        Most outer passes of ``lsq`` and ``windowed`` (whitening refresh, run check and loss
        switch happen between passes).
    initial_damping : float
        Levenberg-Marquardt lambda of ``graph``'s first step (times ``diag(J^T J)``).
    damping_factor : float
        Lambda is divided by it after an accepted step and multiplied after a rejected one.
    min_damping, max_damping : float
        Lambda never drops below ``min_damping``; above ``max_damping`` ``graph`` gives up
        (status ``failed``).
    cost_tol : float
        ``graph`` converges when the relative cost decrease of an accepted step is below this.
    start_cost_tol : float
        The same for a Huber phase that only starts a Cauchy phase (less precision needed),
        in every back end (for ``lsq`` and ``windowed`` it is that pass's ``ftol``).
    step_tol_sigma : float
        ``graph`` also converges when every calibration step is below this many marginal
        standard deviations (and ``lsq`` when every step is below this many of its
        Gauss-Newton standard deviations).
    start_step_factor : float
        A loss phase that only starts the next one (Huber before Cauchy) ends when every
        calibration step is below this multiple of ``step_tol_sigma`` standard deviations (0.2
        std): the next phase starts close enough, and precision is only needed at the end
        (every back end).
    max_noise_updates : int
        ``graph`` re-scales the noise levels to the residuals at most this many times.
    noise_significance : float
        ``graph``'s noise scale counts as different from the configured one only beyond this
        many standard deviations of a variance estimate (``sqrt(2 / dof)`` relative): on data
        that match the configured noise, the fit keeps the configured levels.
    run_check_iteration : int
        ``graph`` checks run consistency once converged or at this iteration, whichever is first.
    scipy_tol : float
        ``xtol``, ``ftol`` and ``gtol`` of ``scipy.optimize.least_squares`` (``lsq``,
        ``windowed``).
    pass_step_tol : float
        ``windowed`` stops its passes when no parameter moved more than this relative amount
        in a pass (and no run was newly down-weighted).
    pose_iterations : int
        Most Gauss-Newton steps of ``lsq``'s pose solve for a fixed calibration (variable
        projection); it stops earlier at ``pose_tol``, after 2-6 steps on mocap runs, while
        the knots between pose fixes with a gyro start far from where the gyro puts them and
        take up to 30 (with 4, ``lsq`` stopped at three times the graph's cost).
    pose_tol : float
        Largest pose update (m, rad) under which that solve stops early.
    """

    max_iterations: int = 100
    max_passes: int = 3
    initial_damping: float = 1e-4
    damping_factor: float = 10.0
    min_damping: float = 1e-9
    max_damping: float = 1e8
    cost_tol: float = 1e-6
    start_cost_tol: float = 1e-4
    step_tol_sigma: float = 0.02
    start_step_factor: float = 10.0
    max_noise_updates: int = 4
    noise_significance: float = 3.0
    run_check_iteration: int = 3
    scipy_tol: float = 1e-12
    pass_step_tol: float = 1e-9
    pose_iterations: int = 30
    pose_tol: float = 1e-10

    def __post_init__(self) -> None:
        for name in ("max_iterations", "max_passes", "pose_iterations", "run_check_iteration"):
            if getattr(self, name) < 1:
                raise InputError(f"solver {name} must be at least 1, got {getattr(self, name)}")
        if not self.start_step_factor >= 1.0:
            raise InputError(f"solver start_step_factor must be at least 1, got "
                             f"{self.start_step_factor}")
        if self.max_noise_updates < 0:
            raise InputError(f"solver max_noise_updates must be at least 0, got "
                             f"{self.max_noise_updates}")
        if not self.noise_significance > 0:
            raise InputError(f"solver noise_significance must be positive, got "
                             f"{self.noise_significance}")
        if not self.damping_factor > 1.0:
            raise InputError(f"solver damping_factor must exceed 1, got {self.damping_factor}")
        if not 0.0 < self.min_damping <= self.initial_damping <= self.max_damping:
            raise InputError("solver damping must satisfy 0 < min_damping <= initial_damping "
                             f"<= max_damping, got {self.min_damping}, {self.initial_damping}, "
                             f"{self.max_damping}")


@dataclass(frozen=True)
class EstimationOptions:
    """What to estimate and how.

    Attributes
    ----------
    model : {"shared", "per-wheel", "auto"}
        ``shared`` (5 parameters), ``per-wheel`` (9), or ``auto``: fit per-wheel, keep it when
        a Wald test says the wheels differ, else fit shared from there
        (:mod:`calib.estimate.model_select`). The CLI's default is ``auto``.
    compare_models : bool
        With ``model="shared"``: also fit per-wheel first (the shared fit starts from it) and
        warn, in the log and the fit record, when the test says the wheels differ.
    marker_offset : bool
        Also estimate the mocap marker position ``(x_m, y_m)`` in the base frame (its yaw is one
        gauge with the mean skew and stays 0). With ``auto`` or ``compare_models`` it goes with
        the shared model only: the per-wheel model's arms take a marker shift as their first
        harmonic over the wheels, so the per-wheel fit carries none.
    clock_offset : bool
        Also estimate one clock offset per run (s, encoder time = mocap time + offset).
    noise : NoiseModel
        Assumed noise standard deviations.
    robust_k : float
        Threshold of the robust loss on whitened residuals (in sigmas); ``inf`` is plain least
        squares.
    loss : {"cauchy", "huber"}
        ``cauchy`` (default): Huber until converged, then a Cauchy (log) tail from there, which
        all but ignores slip bursts and mocap glitches instead of averaging them in; ``huber``
        stops after the first phase (:mod:`calib.estimate.robust`).
    window_s : float
        Window length of the ``windowed`` back end (and of the linear initialiser), s.
    run_outlier_ratio : float
        A run whose residual chi^2 per degree of freedom exceeds this multiple of the median of
        all runs is down-weighted by that ratio and listed in the report.
    solver : SolverParams
        Iteration limit, damping and tolerances of the optimisers.
    estimate_noise : bool
        After the fit, estimate slip and mocap noise from the residuals by variance components
        (:mod:`calib.estimate.variance`) into the calibration's ``noise`` section; False when
        the noise levels were given (flags), which then go into that section as given.
    compare_models : bool
        See ``model``.
    gyro : bool
        Use the runs' yaw-rate gyro (pose fixes only): pose variables at knots about
        ``gyro_step_s`` apart between the fixes, tied by the gyro's heading change, with one
        gyro scale error and delay and a gyro bias per run estimated
        (:mod:`calib.estimate.residuals`); its noise is ``noise.gyro_sigma_radps``.
    gyro_step_s : float
        Spacing of those knots, s.

    Raises
    ------
    InputError
        For an unknown model or loss, or a threshold, window or ratio that is not positive.
    """

    model: ModelChoice = "shared"
    marker_offset: bool = False
    clock_offset: bool = False
    noise: NoiseModel = field(default_factory=NoiseModel)
    robust_k: float = 3.0
    loss: LossName = "cauchy"
    window_s: float = 0.5
    run_outlier_ratio: float = 4.0
    solver: SolverParams = field(default_factory=SolverParams)
    estimate_noise: bool = True
    compare_models: bool = False
    gyro: bool = False
    gyro_step_s: float = 0.25

    def __post_init__(self) -> None:
        if self.model not in MODEL_CHOICES:
            raise InputError(f"unknown model {self.model!r}: expected one of {MODEL_CHOICES}")
        if self.loss not in LOSS_NAMES:
            raise InputError(f"unknown loss {self.loss!r}: expected one of {LOSS_NAMES}")
        if not self.robust_k > 0:
            raise InputError(f"robust_k must be positive (inf for least squares), got "
                             f"{self.robust_k}")
        if not (self.window_s > 0 and np.isfinite(self.window_s)):
            raise InputError(f"window_s must be a positive number of seconds, got "
                             f"{self.window_s}")
        if not (self.gyro_step_s > 0 and np.isfinite(self.gyro_step_s)):
            raise InputError(f"gyro_step_s must be a positive number of seconds, got "
                             f"{self.gyro_step_s}")
        if self.gyro_step_s < MIN_GYRO_STEP_S:
            raise InputError(f"gyro_step_s must be at least {MIN_GYRO_STEP_S:g} s (knots "
                             f"closer than a 1 kHz gyro's samples add no information), got "
                             f"{self.gyro_step_s:g}")
        if not (self.noise.gyro_sigma_radps > 0 and np.isfinite(self.noise.gyro_sigma_radps)):
            raise InputError(f"the gyro noise must be positive, got "
                             f"{self.noise.gyro_sigma_radps} rad/s")
        if not self.run_outlier_ratio > 1:
            raise InputError(f"run_outlier_ratio must exceed 1, got {self.run_outlier_ratio}")
