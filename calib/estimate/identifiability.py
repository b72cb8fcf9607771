"""Identifiability and uncertainty: Fisher information, its condition, weak directions in words.

The information is judged in *natural units*: a skew in units of 0.01 rad (0.57 deg), radius and
arm in percent of their value, the marker offset in cm and a clock offset in 10 ms. A parameter
whose standard deviation exceeds one such unit, or an information matrix whose condition number
in these units exceeds ``1e10``, makes the estimate unreliable (exit code 1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from calib.estimate.problem import Layout, RunData
from calib.types import Array

MAX_CONDITION = 1e10


@dataclass(frozen=True)
class Identifiability:
    """How well the data determine each parameter.

    Attributes
    ----------
    names : tuple of str
    std_natural : ndarray, shape (P,)
        Standard deviations in natural units (see module docstring).
    condition : float
        Condition number of the information in natural units.
    weak_directions : tuple of str
        Sentences naming the weakly observable combinations.
    reliable : bool
    reasons : tuple of str
        Why it is not reliable (empty when it is).
    notes : tuple of str
        Gauge statements that hold whatever the data (marker yaw and mean skew ...).
    """

    names: tuple[str, ...]
    std_natural: Array
    condition: float
    weak_directions: tuple[str, ...]
    reliable: bool
    reasons: tuple[str, ...]
    notes: tuple[str, ...]

    def table(self) -> list[dict[str, float | str]]:
        """One row per parameter: name and std in natural units."""
        return [{"parameter": n, "std_natural_units": float(s)}
                for n, s in zip(self.names, self.std_natural, strict=True)]


def natural_scale(layout: Layout, p: Array) -> Array:
    """Size of one natural unit of every entry of ``p``, shape (P,)."""
    # 0.01 rad, 1 %, 1 cm, 10 ms, a 1 % gyro scale error and a 0.01 rad/s gyro bias are all
    # 0.01 in internal units; lengths are relative.
    return np.array([0.01 * abs(v) if name.startswith(("radius", "arm")) else 0.01
                     for name, v in zip(layout.names, p, strict=True)])


def _group(name: str) -> str:
    for g in ("skew", "radius", "arm", "marker", "clock", "gyro"):
        if name.startswith(g):
            return g
    return name


def _describe(vec: Array, names: Sequence[str], motion: dict[str, float]) -> str:
    """A sentence for a weak direction (an eigenvector in natural units)."""
    weights: dict[str, float] = {}
    for v, n in zip(vec, names, strict=True):
        weights[_group(n)] = weights.get(_group(n), 0.0) + float(v * v)
    involved = {g for g, w in weights.items() if w > 0.15}
    rot, trans = motion["rotation_rad"], motion["translation_m"]
    # The gauge of a marker shift and the arms' first harmonic is mostly arms in natural
    # units (1 cm of marker against 1 % of the arm): a share of 1 % of the lesser names it.
    marker_arm = (weights.get("marker", 0.0), weights.get("arm", 0.0))
    if min(marker_arm) > 0.01 and max(marker_arm) > 0.15:
        return ("the marker offset and the arms form one gauge: they cannot be told apart "
                "(estimate fewer per-wheel parameters or drop --marker-offset)")
    if "arm" in involved and rot < 2 * np.pi:
        return ("this log has too little rotation to separate L from the skews "
                f"(total turn {np.degrees(rot):.0f} deg)")
    if involved >= {"radius", "arm"} and trans < 1.0:
        return ("this log is (nearly) pure rotation: it fixes only L / r, not r and L apart "
                f"(total travel {trans:.2f} m); add translation")
    if "radius" in involved and trans < 1.0:
        return f"this log has too little translation to fix the radius (travel {trans:.2f} m)"
    if "skew" in involved and weights.get("skew", 0) > 0.6:
        signs = np.sign([v for v, n in zip(vec, names, strict=True) if n.startswith("skew")])
        if np.all(signs == signs[0]):
            return "the mean skew (a rotation of all drive directions) is weakly determined"
        return "the differences between the skews are weakly determined"
    if involved == {"radius", "arm"}:
        r = sum(float(v) for v, n in zip(vec, names, strict=True) if n.startswith("radius"))
        a = sum(float(v) for v, n in zip(vec, names, strict=True) if n.startswith("arm"))
        if r * a > 0:
            return ("the common scale of the radius and the arm (the distance driven; the turn "
                    "fixes only r / L) is weakly determined")
    if "clock" in involved:
        return "the clock offset is weakly determined (too little acceleration in the log)"
    order = np.argsort(-np.abs(vec))
    big = [k for k in order[:4] if abs(vec[k]) > 0.3] or [int(order[0])]
    if len(big) == 1:
        return f"{names[big[0]]} is weakly determined"
    sign = 1.0 if vec[big[0]] > 0 else -1.0
    combo = " ".join(f"{'+' if sign * vec[k] > 0 else '-'} {abs(vec[k]):.2f} {names[k]}"
                     for k in big).lstrip("+ ")
    return (f"the combination {combo} (in natural units) is weakly "
            "determined")


def motion_summary(runs: Sequence[RunData]) -> dict[str, float]:
    """Total rotation (rad) and travel (m) over all runs, and their duration (s).

    Measured on poses about every 0.5 s, so that mocap noise does not add up: the mocap poses,
    or for runs whose ground truth is pose fixes (:attr:`RunData.fixes`: two poses say only the
    net turn and distance, nothing of the path between) the nominal dead reckoning of the
    encoders (:meth:`RunData.nominal_path`).
    """
    rot = trans = 0.0
    for r in runs:
        if r.fixes and r.nominal_forward is not None:
            g = r.nominal_path(0.5)
        else:
            step = max(1, round(0.5 / float(np.median(np.diff(r.gt_t)))))
            g = r.gt_pose[::step]
        rot += float(np.sum(np.abs(np.diff(g[:, 2]))))
        trans += float(np.sum(np.hypot(*np.diff(g[:, :2], axis=0).T)))
    dur = sum(float(r.gt_t[-1] - r.gt_t[0]) for r in runs)
    return {"rotation_rad": rot, "translation_m": trans, "duration_s": dur}


#: Pose fixes closer to the fix before them than this share of the travel between them
#: (median over the spans between consecutive fixes of all fix runs) are on *closed paths*.
CLOSED_PATH_RATIO = 0.2

#: With closed paths, the weak directions named are the weakest eigenvectors of the information
#: (natural units) up to this many.
CLOSED_PATH_DIRECTIONS = 2


def closed_path_share(runs: Sequence[RunData]) -> tuple[float, float] | None:
    """How closed the paths between pose fixes are.

    For every span between consecutive fixes of a fix run: the distance between the two fixes
    over the travel of the nominal dead reckoning between them (:meth:`RunData.nominal_path`).

    Returns
    -------
    (share, travel_m) or None
        Median share and median travel (m) over the spans; None without fix runs.
    """
    shares, travels = [], []
    for r in runs:
        if not r.fixes or r.nominal_forward is None:
            continue
        path = r.nominal_path(0.5)
        t = np.linspace(r.gt_t[0], r.gt_t[-1], path.shape[0])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path[:, :2], axis=0).T))])
        along = np.interp(r.gt_t, t, s)
        for k in range(r.gt_t.size - 1):
            travel = float(along[k + 1] - along[k])
            if travel > 0:
                chord = float(np.hypot(*(r.gt_pose[k + 1, :2] - r.gt_pose[k, :2])))
                shares.append(chord / travel)
                travels.append(travel)
    if not shares:
        return None
    return float(np.median(shares)), float(np.median(travels))


def closed_path_reason(runs: Sequence[RunData]) -> str | None:
    """Why pose fixes on closed paths cannot determine the calibration, or None.

    A closed path (a square or a circle back to its start) moves its end fix by little for a
    change of the mean skew or of the radius and arm together: the fixes see those only through
    the path's small failure to close, which slip and every unmodelled error of a real robot
    blur far more than the noise model says (on the OptiOdom sample's squares and circles, start
    and end fixes move the mean skew by about 3.7 deg from the mocap calibration, against a
    reported std of 0.3 to 0.5 deg per skew). So such fixes are refused whatever the
    information says.
    """
    closed = closed_path_share(runs)
    if closed is None or closed[0] >= CLOSED_PATH_RATIO:
        return None
    return (f"the pose fixes are on closed paths (median over the spans between fixes: the "
            f"end is {closed[0]:.0%} of the {closed[1]:.1f} m travelled away from the start): "
            "they see the weak directions only through the small failure to close; drive open "
            "runs that end away from their start (straight lines and arcs, omnical plan "
            "--reference fixes)")


def analyse(
    information: Array, layout: Layout, p: Array, runs: Sequence[RunData],
) -> Identifiability:
    """Judge an information matrix (poses marginalised, shape (P, P)) at the estimate ``p``.

    The standard deviations are those of the noise model (``information``'s inverse), before
    any variance-factor or run-to-run inflation: identifiability is a property of the design.
    """
    scale = natural_scale(layout, p)
    info_n = information * np.outer(scale, scale)
    eigval, eigvec = np.linalg.eigh(0.5 * (info_n + info_n.T))
    eigval = np.maximum(eigval, 0.0)
    cond = float(eigval[-1] / eigval[0]) if eigval[0] > 0 else float("inf")
    cov_n = np.linalg.pinv(info_n)
    std_n = np.sqrt(np.maximum(np.diag(cov_n), 0.0))
    std_n[eigval.min() <= 0] = np.inf
    motion = motion_summary(runs)
    names = layout.names
    weak = []
    for k in range(eigval.size):
        if eigval[k] <= 0 or 1.0 / np.sqrt(eigval[k]) > 1.0 or eigval[-1] / max(eigval[k],
                                                                              1e-300) > 1e8:
            weak.append(_describe(eigvec[:, k], names, motion))
    reasons = []
    bad = [n for n, s in zip(names, std_n, strict=True) if not np.isfinite(s) or s > 1.0]
    if bad:
        reasons.append(f"parameters {', '.join(bad)} are not determined to one natural unit")
    if cond > MAX_CONDITION:
        reasons.append(f"the information matrix is ill-conditioned ({cond:.1e})")
    closed = closed_path_reason(runs)
    if closed is not None:
        reasons.append(closed)
        weak += [_describe(eigvec[:, k], names, motion)
                 for k in range(min(CLOSED_PATH_DIRECTIONS, eigval.size))]
    notes = []
    if layout.marker:
        notes.append("marker yaw and mean skew form one gauge: the marker yaw is fixed at 0 and "
                     "any mounting yaw of the mocap body shows up in the mean skew")
    return Identifiability(names, std_n, cond, tuple(dict.fromkeys(weak)), not reasons,
                           tuple(reasons), tuple(notes))
