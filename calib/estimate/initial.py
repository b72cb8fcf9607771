"""Linear initialiser: a general 3x3 forward matrix by linear least squares, then geometry.

No guess is needed. Over windows of about ``window_s`` the heading change is linear in the third
row of ``F`` (twist = F w); with the mocap heading along the window, the world displacement is
linear in its first two rows (Lin et al. 2019 use the same idea). The fitted ``F`` is inverted
to the wheel matrix, whose rows give each wheel's drive direction (so its skew), radius and arm.

Pose fixes (:attr:`calib.estimate.problem.RunData.fixes`: a few poses per run, measured by hand)
have no heading along the run to rotate the displacements with, and one window per run; on
turning runs the linear fit is then far off. With fixes the start is the nominal robot
(:attr:`~calib.estimate.problem.RunData.nominal_forward`), which the fixes runs' own (nonlinear)
fit then moves from.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from calib import se2
from calib.errors import EstimationError
from calib.estimate.problem import RunData, window_group
from calib.types import Array


def linear_forward_matrix(runs: Sequence[RunData], window_s: float = 0.5) -> Array:
    """Fit the forward matrix ``F`` (shape (3, n)) from all runs by linear least squares.

    When any run's ground truth is pose fixes and the nominal robot is known, returns the
    nominal forward matrix instead (see the module docstring).

    Raises
    ------
    EstimationError
        If the windows do not excite every wheel (singular system).
    """
    nominal = [r.nominal_forward for r in runs if r.fixes and r.nominal_forward is not None]
    if nominal:
        check_fixes_against_nominal(runs)
        return np.array(nominal[0], dtype=float)
    rows_th, rhs_th, rows_xy, rhs_xy = [], [], [], []
    for run in runs:
        g = run.grid(0.0)
        group = window_group(run, window_s)
        win = g.win // group
        n_win = int(win[-1]) + 1
        ia = np.arange(n_win) * group
        ib = np.minimum(ia + group, run.gt_t.size - 1)
        # Mocap heading at the middle of each increment (interpolated, unwrapped).
        t0 = np.concatenate([[run.gt_t[0]], run.gt_t[0] + np.cumsum(g.dt)[:-1]])
        th = np.interp(t0 + 0.5 * g.dt, run.gt_t, run.gt_pose[:, 2])
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        n = g.phi.shape[1]
        sum_phi = np.stack([np.bincount(win, g.phi[:, j], minlength=n_win) for j in range(n)], 1)
        cphi = np.stack([np.bincount(win, (c * g.phi)[:, j], minlength=n_win)
                         for j in range(n)], 1)
        sphi = np.stack([np.bincount(win, (s * g.phi)[:, j], minlength=n_win)
                         for j in range(n)], 1)
        rows_th.append(sum_phi)
        rhs_th.append(run.gt_pose[ib, 2] - run.gt_pose[ia, 2])
        # dx = a.(sum c phi) - b.(sum s phi); dy = a.(sum s phi) + b.(sum c phi)
        rows_xy.append(np.concatenate([np.hstack([cphi, -sphi]), np.hstack([sphi, cphi])]))
        rhs_xy.append(np.concatenate([run.gt_pose[ib, 0] - run.gt_pose[ia, 0],
                                      run.gt_pose[ib, 1] - run.gt_pose[ia, 1]]))
    a_th, b_th = np.concatenate(rows_th), np.concatenate(rhs_th)
    a_xy, b_xy = np.concatenate(rows_xy), np.concatenate(rhs_xy)
    if np.linalg.matrix_rank(a_xy) < a_xy.shape[1] or np.linalg.matrix_rank(a_th) < a_th.shape[1]:
        raise EstimationError(
            "the logs do not excite every wheel: the linear initialiser's system is singular"
        )
    f3 = np.linalg.lstsq(a_th, b_th, rcond=None)[0]
    ab = np.linalg.lstsq(a_xy, b_xy, rcond=None)[0]
    n = a_th.shape[1]
    return np.vstack([ab[:n], ab[n:], f3])


#: Largest median miss of the nominal dead reckoning at the last fix of a run, as a share of the
#: run's travel, that a pose-fix calibration starts from (a few degrees of skew miss by 5-25 %).
MAX_NOMINAL_MISS = 0.5


def check_fixes_against_nominal(runs: Sequence[RunData]) -> None:
    """Refuse pose fixes that the nominal robot misses by far: a wrong robot file or fixes.

    For every fix run, the nominal dead reckoning (:meth:`RunData.nominal_path`) from its first
    fix to its last, and the distance to the last fix over the travel. Without the linear
    initialiser's check of the drive directions (:func:`geometry_from_forward`), this is what
    catches a flipped encoder sign, a wrong tick resolution, or fixes in other units or of
    other runs.

    Before that, :func:`fix_frame_problem` names fixes whose yaw or axes disagree with the
    wheels in a way a unit or a sign explains.

    Raises
    ------
    EstimationError
        If the median share exceeds :data:`MAX_NOMINAL_MISS`, or the fixes' frame is wrong.
    """
    problem = fix_frame_problem(runs)
    if problem is not None:
        raise EstimationError(problem)
    miss = []
    for r in runs:
        if not r.fixes or r.nominal_forward is None:
            continue
        path = r.nominal_path(0.5)
        travel = float(np.sum(np.hypot(*np.diff(path[:, :2], axis=0).T)))
        off = float(np.hypot(*(path[-1, :2] - r.gt_pose[-1, :2])))
        miss.append((off / max(travel, 0.1), off, travel, r.name))
    if not miss:
        return
    share = float(np.median([m[0] for m in miss]))
    if share > MAX_NOMINAL_MISS:
        worst = max(miss)
        raise EstimationError(
            f"the nominal robot's dead reckoning misses the pose fixes by {share:.0%} of the "
            f"travel (median over {len(miss)} runs; run {worst[3]!r}: {worst[1]:.2f} m after "
            f"{worst[2]:.2f} m): check encoder_sign, ticks_per_rev and beta_deg in the robot "
            "file, and that the fixes (units, runs, stamps) belong to these logs")


#: A nominal turn between two fixes, wrapped to (-180, 180] deg, beyond this (rad) is a turn
#: that the nominal robot's own error (tens of degrees over metres of travel with a few
#: degrees of skew) cannot fake: :func:`fix_frame_problem` judges the fixes' yaw by such turns.
FIX_TURN_CLEAR_RAD = np.radians(45.0)


def fix_frame_problem(runs: Sequence[RunData]) -> str | None:
    """What a unit or a sign makes wrong in pose fixes, judged against the nominal robot.

    Between consecutive fixes of each run, the nominal dead reckoning's heading change and its
    displacement in the robot's frame at the earlier fix, against the fixes'. The nominal robot
    misses the heading by tens of degrees over a few metres, and whole turns wrap, so the yaw
    is judged by clear turns only (wrapped, between :data:`FIX_TURN_CLEAR_RAD` and 180 deg
    less that):

    - every fix's ``yaw_deg`` within +-pi while the wheels turned clearly between two fixes
      that differ by less than 2 pi "degrees": radians in the degree column;
    - the fixes' turn of the other sense than the wheels' in most clear turns: a flipped yaw.

    The displacements, fitted as one 2x2 map from the wheels' to the fixes': a negative
    determinant is a mirror (``x_m`` and ``y_m`` swapped, or one of them negated).

    Parameters
    ----------
    runs : sequence of RunData
        Runs whose ground truth are fixes (others are skipped), with a nominal robot.

    Returns
    -------
    str or None
        The problem in words, or None.
    """
    yaw: list[Array] = []
    th_w: list[Array] = []
    th_f: list[Array] = []
    d_w: list[Array] = []
    d_f: list[Array] = []
    for r in runs:
        if not r.fixes or r.nominal_forward is None or r.gt_t.size < 2:
            continue
        nom = r.nominal_poses(r.gt_t)
        yaw.append(r.gt_pose[:, 2])
        th_w.append(se2.wrap_angle(np.diff(nom[:, 2])))
        th_f.append(se2.wrap_angle(np.diff(r.gt_pose[:, 2])))
        for poses, out in ((nom, d_w), (r.gt_pose, d_f)):
            dxy = np.diff(poses[:, :2], axis=0)
            c, s = np.cos(poses[:-1, 2]), np.sin(poses[:-1, 2])
            out.append(np.stack([c * dxy[:, 0] + s * dxy[:, 1],
                                 -s * dxy[:, 0] + c * dxy[:, 1]], axis=1))
    if not yaw:
        return None
    w, f = np.concatenate(th_w), np.concatenate(th_f)
    clear = (np.abs(w) > FIX_TURN_CLEAR_RAD) & (np.abs(w) < np.pi - FIX_TURN_CLEAR_RAD)
    yaw_deg = np.degrees(np.concatenate(yaw))  # the file's column (read as degrees)
    if (np.all(np.abs(yaw_deg) <= np.pi + 1e-9)
            and np.any((np.abs(w) > FIX_TURN_CLEAR_RAD) & (np.abs(np.degrees(f)) < 2 * np.pi))):
        turn = float(np.degrees(np.max(np.abs(w))))
        return (f"every pose fix's yaw_deg lies within +-3.14 while the wheels turn up to "
                f"{turn:.0f} deg between fixes: the yaw looks like radians; give yaw_deg in "
                "degrees")
    if np.count_nonzero(clear) >= 2:
        opposite = np.sign(f[clear]) != np.sign(w[clear])
        if np.mean(opposite) >= 0.8:
            return (f"the pose fixes turn the other way than the wheels in "
                    f"{np.count_nonzero(opposite)} of {opposite.size} clear turns: is yaw_deg's "
                    "sign flipped? it is positive counterclockwise, seen from above")
    dw, df = np.concatenate(d_w), np.concatenate(d_f)
    if dw.shape[0] >= 2 and float(np.sum(np.hypot(*dw.T))) > 0.5:
        a = np.linalg.lstsq(dw, df, rcond=None)[0].T  # df ~ a @ dw
        det = float(np.linalg.det(a))
        if det < -0.5:
            return (f"the pose fixes' positions are a mirror image of the wheels' motion (the "
                    f"fitted map has determinant {det:.2f}): are x_m and y_m swapped, or one of "
                    "them negated?")
    return None


def geometry_from_forward(fmat: Array, beta: Array) -> tuple[Array, Array, Array]:
    """Per-wheel skew (rad), radius (m) and arm (m) from a forward matrix.

    Raises
    ------
    EstimationError
        If a fitted drive direction is far (> 30 deg) from the nominal one: a flipped encoder
        sign or wrong ``beta``.
    """
    w = np.linalg.pinv(fmat)  # wheel matrix, rows (1/r)[cos(b - a), sin(b - a), L cos a]
    radius = 1.0 / np.hypot(w[:, 0], w[:, 1])
    direction = np.arctan2(w[:, 1], w[:, 0])
    alpha = (beta - direction + np.pi) % (2 * np.pi) - np.pi
    bad = np.abs(alpha) > np.radians(30)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise EstimationError(
            f"wheel {i + 1}: its fitted drive direction is {np.degrees(direction[i]):.1f} deg but "
            f"the robot file says beta = {np.degrees(beta[i]):.1f} deg; check encoder_sign and "
            "beta_deg of that wheel"
        )
    arm = w[:, 2] * radius / np.cos(alpha)
    if np.any(arm <= 0):
        raise EstimationError(
            "the fitted arms are not positive: the rotation sign of the encoders disagrees with "
            "the ground truth (check encoder_sign)"
        )
    return alpha, radius, arm
