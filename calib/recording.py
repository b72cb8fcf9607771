"""What to record when the logs cannot determine the calibration.

:func:`recording_advice` turns the parameters the data leave undetermined (their standard
deviation in natural units above 1, :mod:`calib.estimate.identifiability`) into the motion that
determines them, for the message of an unreliable calibration (exit code 1).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["MOTION_FOR", "recording_advice"]

#: The motion that determines each parameter group, in the order the advice lists them.
MOTION_FOR = {
    "skew": "straight runs in several directions (forward, sideways, diagonal, both ways)",
    "radius": "long straight runs (several metres in all)",
    "arm": "turns in place, a few full turns each way",
    "marker": "turns in place, around which the marker draws a circle (or --no-marker-offset)",
    "clock": "starts and stops with sharp accelerations (or drop --clock-offset)",
    "gyro": "turns at several rates with the gyro logging throughout",
}


def _group(name: str) -> str | None:
    return next((g for g in MOTION_FOR if name.startswith(g)), None)


def recording_advice(names: Sequence[str], std_natural: ArrayLike) -> str:
    """What to record so that the undetermined parameters are determined.

    Parameters
    ----------
    names : sequence of str
        Parameter names (``skew_1``, ``radius``, ``arm_2``, ``marker_x``, ``clock_1`` ...).
    std_natural : array_like, shape (P,)
        Their standard deviations in natural units (0.01 rad, 1 %, 1 cm, 10 ms); those above 1
        are undetermined. When none is, the weakest parameter's group is advised.

    Returns
    -------
    str
        One sentence starting ``record instead: ``.
    """
    std = np.asarray(std_natural, dtype=float)
    bad = [n for n, s in zip(names, std, strict=True) if not s <= 1.0]
    if not bad and std.size:
        bad = [names[int(np.nanargmax(np.where(np.isfinite(std), std, np.inf)))]]
    groups = {_group(n) for n in bad}
    motions = [m for g, m in MOTION_FOR.items() if g in groups] or [MOTION_FOR["skew"],
                                                                   MOTION_FOR["arm"]]
    listed = " ".join(f"({k}) {m}" for k, m in enumerate(motions, start=1))
    return (f"record instead: {listed}, in runs of a minute or more that mix them (omnical plan "
            "designs one)")
