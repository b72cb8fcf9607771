"""The registry of back ends: one name, one solver, one signature.

Every back end is a :data:`Solver`: it takes the prepared runs, the layout of the estimation
vector, the linear initialiser's start ``p0``, the nominal drive directions and the options, and
returns a :class:`calib.estimate.solution.Solution` built by the shared finishing step
(:func:`calib.estimate.solution.finish`). Adding a back end is one module and one entry here
(and its name in :data:`calib.types.EstimatorName`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TypeAlias

from calib.estimate.graph import solve_graph
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import Layout, RunData
from calib.estimate.solution import Solution
from calib.types import Array, EstimatorName

__all__ = ["BACKENDS", "ESTIMATORS", "Solver"]

#: ``solver(runs, layout, p0 (P,), beta (n,) rad, options, log) -> Solution``.
Solver: TypeAlias = Callable[
    [Sequence[RunData], Layout, Array, Array, EstimationOptions, Callable[[str], None]],
    Solution,
]

def solve_lsq(runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
              options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
              ) -> Solution:
    """:func:`calib.estimate.lsq.solve_lsq`, imported on first use (``scipy.optimize`` takes
    0.15 s of CPU to import, which a fit that stays with the graph does not need)."""
    from calib.estimate import lsq

    return lsq.solve_lsq(runs, layout, p0, beta, options, log)


def solve_windowed(runs: Sequence[RunData], layout: Layout, p0: Array, beta: Array,
                   options: EstimationOptions, log: Callable[[str], None] = lambda m: None,
                   ) -> Solution:
    """:func:`calib.estimate.windowed.solve_windowed`, imported on first use (it needs
    ``scipy.optimize`` through :mod:`calib.estimate.lsq`)."""
    from calib.estimate import windowed

    return windowed.solve_windowed(runs, layout, p0, beta, options, log)


#: Back end of each estimator name.
BACKENDS: dict[EstimatorName, Solver] = {
    "graph": solve_graph,
    "lsq": solve_lsq,
    "windowed": solve_windowed,
}

#: The estimator names, in the order of :data:`calib.types.ESTIMATOR_NAMES`.
ESTIMATORS: tuple[EstimatorName, ...] = tuple(BACKENDS)
