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


# ---------------------------------------------------------------- one concern per module
#: Longest module of the library and the simulator (lines): a module beyond it holds several
#: concerns and becomes a package with one module per concern.
MAX_MODULE_LINES = 700


def _modules(*packages: str) -> list[Path]:
    return sorted(p for pkg in packages for p in (ROOT / pkg).rglob("*.py"))


def _imported(path: Path) -> list[str]:
    """Every module a file imports (absolute names; ``from x import y`` gives x and x.y)."""
    out: list[str] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append(node.module)
            out += [f"{node.module}.{a.name}" for a in node.names]
    return out


def test_no_module_is_longer_than_the_limit():
    long = {str(p.relative_to(ROOT)): n for p in _modules("calib", "sim")
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES}
    assert not long, f"modules over {MAX_MODULE_LINES} lines: {long}"


def test_the_library_does_not_import_its_demo():
    offenders = [str(p.relative_to(ROOT)) for p in _modules("calib", "sim")
                 if p.name != "demo.py" and any(n == "calib.demo" or n.startswith("calib.demo.")
                                                for n in _imported(p))]
    assert not offenders


def test_the_simulator_uses_only_public_calib_modules():
    offenders = [f"{p.relative_to(ROOT)}: {n}" for p in _modules("sim") for n in _imported(p)
                 if n.startswith("calib.") and any(part.startswith("_")
                                                   for part in n.split(".")[1:])]
    assert not offenders


def test_nothing_outside_a_command_line_imports_one():
    """The library never depends on its command lines: policy a Python user needs lives in the
    library, and ``calib/cli`` and ``sim/cli`` parse arguments and print. (``sim/datasets.py``
    remakes the bundled logs by running the commands its manifest records.)"""
    offenders = [f"{p.relative_to(ROOT)}: {n}" for p in _modules("calib", "sim")
                 if "cli" not in p.relative_to(ROOT).parts[:2] and p.name != "datasets.py"
                 for n in _imported(p)
                 if n.split(".")[:2] in (["calib", "cli"], ["sim", "cli"])]
    assert not offenders


def test_a_command_line_defines_no_library_types():
    """A command-line module holds parsers, argument types and printing: no dataclass (a value
    the library would need; that no library module imports a command line is checked above)."""
    offenders = []
    for p in _modules("calib/cli", "sim/cli"):
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ClassDef) and any(
                    (isinstance(d, ast.Name) and d.id == "dataclass")
                    or (isinstance(d, ast.Call) and getattr(d.func, "id", "") == "dataclass")
                    for d in node.decorator_list):
                offenders.append(f"{p.relative_to(ROOT)}: {node.name}")
    assert not offenders
