"""Trajectories by name (:func:`make_trajectory`, the CLI's ``--trajectory``)."""

from __future__ import annotations

import numpy as np

from calib.errors import InputError
from sim.trajectories.base import Trajectory, positive
from sim.trajectories.smooth import circle, exciting, rotation, still
from sim.trajectories.waypoints import line, square

#: Names accepted by :func:`make_trajectory` (and ``omnical simulate --trajectory``).
TRAJECTORY_NAMES = (
    "exciting", "square", "square-cw", "umbmark", "circle", "line", "rotation", "still",
)



# --------------------------------------------------------------------------- by name
def make_trajectory(name: str, duration_s: float, rng: np.random.Generator) -> Trajectory:
    """A named trajectory that fills ``duration_s`` (the CLI's ``--trajectory``).

    ``exciting`` (default of the CLI), ``circle`` and ``still`` last exactly ``duration_s``;
    ``square``, ``square-cw``, ``umbmark`` and ``line`` (2 m back and forth) repeat laps and
    ``rotation`` turns as long as fits (at least one lap or turn). The robot stands still for
    whatever is left of ``duration_s``.

    Parameters
    ----------
    name : str
        One of :data:`TRAJECTORY_NAMES`.
    duration_s : float
        Wanted length in s.
    rng : numpy.random.Generator
        Used by the random ones (``exciting``).

    Returns
    -------
    Trajectory
    """
    d = positive(duration_s, "duration_s")
    if name == "exciting":
        return exciting(rng, d)
    if name == "circle":
        return circle(d)
    if name == "still":
        return still(d)
    if name in ("square", "square-cw", "umbmark"):
        direction = {"square": "ccw", "square-cw": "cw", "umbmark": "both"}[name]
        per_lap = square(direction=direction).duration_s
        return square(direction=direction, laps=max(1, int(d // per_lap)))
    if name == "rotation":
        per_turn = rotation(turns=1.0).duration_s
        return rotation(turns=max(1.0, float(d // per_turn)))
    if name == "line":
        per_lap = line(laps=1).duration_s
        return line(laps=max(1, int(d // per_lap)))
    raise InputError(f"unknown trajectory {name!r}: expected one of {', '.join(TRAJECTORY_NAMES)}")
