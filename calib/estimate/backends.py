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
from calib.estimate.lsq import solve_lsq
from calib.estimate.options import EstimationOptions
from calib.estimate.problem import Layout, RunData
from calib.estimate.solution import Solution
from calib.estimate.windowed import solve_windowed
from calib.types import Array, EstimatorName

__all__ = ["BACKENDS", "ESTIMATORS", "Solver"]

#: ``solver(runs, layout, p0 (P,), beta (n,) rad, options, log) -> Solution``.
Solver: TypeAlias = Callable[
    [Sequence[RunData], Layout, Array, Array, EstimationOptions, Callable[[str], None]],
    Solution,
]

#: Back end of each estimator name.
BACKENDS: dict[EstimatorName, Solver] = {
    "graph": solve_graph,
    "lsq": solve_lsq,
    "windowed": solve_windowed,
}

#: The estimator names, in the order of :data:`calib.types.ESTIMATOR_NAMES`.
ESTIMATORS: tuple[EstimatorName, ...] = tuple(BACKENDS)
