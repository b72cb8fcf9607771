"""The notebooks: stored without outputs, listed in their README, each asking its questions
and answering each with a figure when executed; what they call works."""

from __future__ import annotations

import math
import re
from pathlib import Path

import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient

from calib.errors import InputError
from calib.robot import Robot
from sim.kinematic import simulate_kinematic
from sim.notebook_support import (
    FAST_ENV,
    drift_against_skew,
    fast_mode,
    fig3_trajectory,
    plot_drift,
    plot_fix_layouts,
    plot_fix_std_ratio,
    plot_fix_zscores,
    plot_gyro_effect,
    plot_normalised_errors,
    plot_optiodom_summary,
    plot_rmse_against_bound,
    plot_skew_paths,
    skew_paths,
    skewed,
)
from sim.plan import open_line_runs
from sim.trajectories import square

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
PATHS = sorted(NOTEBOOKS.glob("*.ipynb"))
#: The line of a notebook's first cell after which it lists its questions ("1. ...", "2. ...").
QUESTIONS = "**Questions**"
#: Ends a question that only the shared OptiOdom sample can answer.
NEEDS_SAMPLE = "(needs the OptiOdom sample)"
PNG = "image/png"


def questions(nb: nbformat.NotebookNode) -> list[str]:
    """The numbered list under the :data:`QUESTIONS` line of the first cell, one string each
    (an item may go on over indented lines; the first blank line after the list ends it)."""
    lines = nb.cells[0].source.splitlines()
    if nb.cells[0].cell_type != "markdown" or QUESTIONS not in lines:
        return []
    items: list[str] = []
    for line in lines[lines.index(QUESTIONS) + 1:]:
        if re.match(r"\d+\. ", line):
            items.append(line.split(". ", 1)[1])
        elif items and line.startswith("   ") and line.strip():
            items[-1] += " " + line.strip()
        elif items or line.strip():
            break
    return items


def figures(cell: nbformat.NotebookNode) -> list[str]:
    """The PNG images a code cell's outputs hold (base64)."""
    return [o["data"][PNG] for o in cell.get("outputs", []) if PNG in o.get("data", {})]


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


@pytest.mark.parametrize("path", PATHS, ids=[p.name for p in PATHS])
def test_notebook_says_what_it_asks_and_shows_figures_inline(path: Path) -> None:
    nb = nbformat.read(path, as_version=4)
    asked = questions(nb)
    assert asked, f"{path.name}: no numbered list under {QUESTIONS} in the first cell"
    assert all(q.rstrip().endswith(("?", f"? {NEEDS_SAMPLE}")) for q in asked), asked
    code = [c for c in nb.cells if c.cell_type == "code"]
    # Figures inline: the inline backend's PNG formatter even under MPLBACKEND=Agg (CI), and
    # no notebook switches the backend itself.
    assert code[0].source.startswith("%matplotlib inline"), path.name
    for cell in code:
        assert "matplotlib.use" not in cell.source, f"{path.name}: switches the backend"
    assert nb.cells[-1].cell_type == "markdown", f"{path.name}: ends without words"


def _executed(path: Path, monkeypatch: pytest.MonkeyPatch) -> nbformat.NotebookNode:
    """``path`` run as CI runs it: fast mode, ``MPLBACKEND=Agg``, in the notebook's folder."""
    monkeypatch.setenv(FAST_ENV, "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3",
                   resources={"metadata": {"path": str(path.parent)}}).execute()
    return nb


@pytest.mark.slow
@pytest.mark.parametrize("path", PATHS, ids=[p.name for p in PATHS])
def test_executed_notebook_holds_a_figure_per_question(path: Path, request: pytest.FixtureRequest,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    nb = nbformat.read(path, as_version=4)
    asked = questions(nb)
    if any(q.endswith(NEEDS_SAMPLE) for q in asked):
        request.getfixturevalue("optiodom_dir")  # fails loudly without the sample
    nb = _executed(path, monkeypatch)
    shown = [figures(c) for c in nb.cells]
    assert sum(map(len, shown)) >= len(asked), (
        f"{path.name}: {sum(map(len, shown))} figures for {len(asked)} questions")
    for k, images in enumerate(shown):
        # Each figure once (no second copy from the backend), and words after it.
        assert len(set(images)) == len(images), f"{path.name}: cell {k} shows a figure twice"
        if images:
            words = nb.cells[k + 1] if k + 1 < len(nb.cells) else None
            assert words is not None and words.cell_type == "markdown", (
                f"{path.name}: the figure of cell {k} is not followed by words on it")


def test_questions_are_read_from_the_first_cell() -> None:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell(
        "# T\n\nIntro.\n\n**Questions**\n\n1. One\n   more?\n2. Two? (needs the OptiOdom sample)\n"
        "\nThen:\n\n1. not a question\n")])
    assert questions(nb) == ["One more?", "Two? (needs the OptiOdom sample)"]
    nb.cells[0].source = "# T\n\n1. a list, but no questions line\n"
    assert questions(nb) == []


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


def test_the_notebook_plots_draw_what_they_are_given() -> None:
    names = ("a", "b", "c")
    z = np.array([[0.5, -1.0, 2.0], [0.1, 0.2, -0.3]])
    fig = plot_normalised_errors(z, names)
    np.testing.assert_allclose(np.concatenate([ln.get_ydata() for ln in fig.axes[0].lines[:3]]),
                               z.T.ravel())
    summary = {"rmse_over_crb": np.array([1.0, 1.2, 0.8]),
               "reported_over_empirical": np.array([0.9, 1.1, 1.0])}
    fig = plot_rmse_against_bound(summary, names, rmse_range=(0.5, 1.5))
    heights = [p.get_height() for bars in fig.axes[0].containers for p in bars]
    np.testing.assert_allclose(heights, [1.0, 1.2, 0.8, 0.9, 1.1, 1.0])
    fig = plot_fix_zscores({"fixes": np.array([0.0, 1.0, -9.0])})
    assert fig.axes[0].get_legend_handles_labels()[1] == ["fixes (3 values)", "N(0, 1)"]
    ratio = {"gyro_over_fixes": np.array([0.9, 0.95, 1.0]),
             "bound_gyro_over_fixes": np.array([0.8, 0.85, 0.9])}
    fig = plot_fix_std_ratio(ratio, names)
    np.testing.assert_allclose([p.get_height() for bars in fig.axes[0].containers for p in bars],
                               [0.9, 0.95, 1.0, 0.8, 0.85, 0.9])
    runs = open_line_runs(Robot.nominal_omr4(), n=2)
    fig = plot_fix_layouts(runs)
    assert len(fig.axes) == 1 and len(fig.axes[0].lines) == 3 * len(runs)


def test_gyro_effect_draws_a_panel_per_robot() -> None:
    from calib.demo import FilterCase

    t = np.linspace(0.0, 1.0, 5)
    cases = [FilterCase(f"{robot}, {sensors}", None, 0.0, gated, 0, t, err, err)  # type: ignore[arg-type]
             for robot, err in (("nominal", t * 0.1), ("calibrated", t * 0.001))
             for sensors, gated in (("encoders", 0), ("encoders + gyro", 7))]
    fig = plot_gyro_effect(cases)
    assert [ax.get_title() for ax in fig.axes] == ["nominal", "calibrated"]
    np.testing.assert_allclose(fig.axes[0].lines[0].get_ydata(), t * 100)  # mm
    assert fig.axes[1].get_legend_handles_labels()[1] == ["encoders (0 gated)",
                                                           "encoders + gyro (7 gated)"]
