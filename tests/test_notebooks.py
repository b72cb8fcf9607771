"""The notebooks: stored without outputs, listed in their README; what they call works."""

from __future__ import annotations

import math
from pathlib import Path

import nbformat
import numpy as np
import pytest

from calib.errors import InputError
from calib.robot import Robot
from sim.kinematic import simulate_kinematic
from sim.notebook_support import (
    FAST_ENV,
    drift_against_skew,
    fast_mode,
    fig3_trajectory,
    plot_drift,
    plot_optiodom_summary,
    plot_skew_paths,
    skew_paths,
    skewed,
)
from sim.trajectories import square

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))


def test_there_are_the_notebooks() -> None:
    names = {p.name for p in PATHS}
    assert {"estimation_error.ipynb", "kinematics_skew.ipynb", "optiodom.ipynb",
            "odometry_ekf.ipynb"} <= names
    readme = (NOTEBOOKS / "README.md").read_text(encoding="utf-8")
    for name in names:
        assert f"`{name}`" in readme, name


@pytest.mark.parametrize("path", PATHS, ids=[p.name for p in PATHS])
def test_notebook_is_stored_without_outputs(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    nbformat.validate(nb)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert code, "a notebook without code"
    for cell in code:
        assert cell.outputs == [], f"{path.name}: a cell has outputs"
        assert cell.execution_count is None, f"{path.name}: a cell has an execution count"
    # Notebooks call the library: no function or class of their own.
    for cell in code:
        assert not any(line.startswith(("def ", "class ")) for line in cell.source.splitlines())


def test_fast_mode_follows_the_environment(monkeypatch) -> None:
    for value, expected in (("1", True), ("yes", True), ("0", False), ("", False)):
        monkeypatch.setenv(FAST_ENV, value)
        assert fast_mode() is expected
    monkeypatch.delenv(FAST_ENV)
    assert fast_mode() is False


def test_skewed_sets_every_skew() -> None:
    nominal = Robot.nominal_omr4()
    bent = skewed(nominal, [1.0, -2.0, 0.5])
    assert [w.skew_deg for w in bent.wheels] == [1.0, -2.0, 0.5]
    assert [w.radius_m for w in bent.wheels] == [w.radius_m for w in nominal.wheels]
    for bad in ([1.0, 2.0], [1.0, math.nan, 0.0]):
        with pytest.raises(InputError, match="3 finite skew angles"):
            skewed(nominal, bad)


def test_same_wheel_commands_give_the_commanded_path_only_without_skew() -> None:
    nominal = Robot.nominal_omr4()
    traj = fig3_trajectory()
    body = simulate_kinematic(nominal, traj, traj.duration_s, np.random.default_rng(0),
                              drive="body")
    straight = skew_paths(nominal, [0.0, 0.0, 0.0], traj)
    np.testing.assert_allclose(straight.paths["commanded"], body.pose, atol=1e-9)
    np.testing.assert_allclose(straight.paths["skewed"], body.pose, atol=1e-9)
    # The command ends where the waypoints do (back at the start).
    np.testing.assert_allclose(straight.paths["commanded"][-1, :2], [0.0, 0.0], atol=1e-6)

    bent = skew_paths(nominal, [1.0, -2.0, 0.5], traj, dynamic=True)
    off = bent.final_offsets()
    assert off["commanded"] == 0.0 and off["skewed"] > 0.1
    # The dynamics add lag to the same drift: close to the kinematic end, not on it.
    assert 0.0 < abs(off["skewed, dynamic"] - off["skewed"]) < 0.5 * off["skewed"]
    # Same wheel commands: the skewed robot's wheels turn at exactly the nominal rates.
    cmd = nominal.wheel_matrix() @ np.asarray(traj.twist(bent.t[:-1] + 0.5e-3)).T
    np.testing.assert_allclose(bent.wheel_rates, cmd.T, atol=1e-9)
    assert set(bent.final_headings_deg()) == set(bent.paths)


def test_drift_grows_in_proportion_to_small_skews() -> None:
    nominal = Robot.nominal_omr4()
    traj = square(side_m=0.5)
    skew, offset = drift_against_skew(nominal, [0.5, -0.5, 0.25], (0.0, 0.5, 1.0, 2.0), traj,
                                      step_hz=200.0)
    np.testing.assert_allclose(skew, [0.0, 0.25, 0.5, 1.0])
    assert offset[0] == 0.0
    np.testing.assert_allclose(offset[2:] / offset[1], [2.0, 4.0], rtol=0.05)


def test_plots_draw_what_they_are_given() -> None:
    nominal = Robot.nominal_omr4()
    sp = skew_paths(nominal, [1.0, -1.0, 0.0], square(side_m=0.5), step_hz=200.0)
    fig = plot_skew_paths(sp)
    assert [ln.get_label() for ln in fig.axes[0].lines][:2] == ["commanded", "skewed"]
    fig = plot_drift(np.array([0.0, 1.0]), np.array([0.0, 0.02]))
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), [0.0, 2.0])  # cm
    summary = {k: {"mean_final_position_m": 0.1 * i, "max_final_position_m": 0.2 * i,
                   "mean_final_heading_deg": 3.0 * i}
               for i, k in enumerate(("nominal", "calibrated", "lin_et_al"), start=1)}
    fig = plot_optiodom_summary(summary)
    heights = [[p.get_height() for p in ax.patches] for ax in fig.axes]
    np.testing.assert_allclose(heights, [[0.1, 0.2, 0.3], [0.2, 0.4, 0.6], [3.0, 6.0, 9.0]])
