"""The package layout: ``calib`` never imports ``sim``, and the log I/O does not load the filter.

Each check runs in a fresh interpreter, so that what another test imported does not count.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _loaded_after(statement: str) -> set[str]:
    code = f"import sys\n{statement}\nprint('\\n'.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd=ROOT)
    return set(out.stdout.split())


def test_calib_never_imports_sim():
    offenders = []
    for path in sorted((ROOT / "calib").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            offenders += [f"{path.relative_to(ROOT)}: {n}" for n in names
                          if n == "sim" or n.startswith("sim.")]
    assert not offenders


@pytest.mark.parametrize("statement", ["import calib.io", "from calib.io import read_logs",
                                       "import calib.odometry.track"])
def test_log_io_does_not_load_the_filter(statement):
    loaded = _loaded_after(statement)
    assert "filterpy" not in loaded
    assert "calib.odometry.ekf" not in loaded


def test_odometry_names_load_on_first_use():
    loaded = _loaded_after("from calib.odometry import OdometryConfig, run_batch, OdometryTrack")
    assert {"calib.odometry.ekf", "calib.odometry.batch", "filterpy"} <= loaded
    import calib.odometry as odometry

    assert sorted(odometry.__all__) == sorted(odometry._HOME)
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        _ = odometry.nothing
