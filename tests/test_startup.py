"""First contact: building the parser (``omnical --help``) and ``omnical info`` load no heavy
module; the deferred defaults of the subcommands are the libraries' own."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from calib.cli.common import is_default
from calib.cli.main import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
#: Modules that only a command that needs them may load.
HEAVY = ("gtsam", "dask", "distributed", "scipy.stats", "matplotlib", "filterpy", "pyarrow")


def _loaded_after(code: str, names: tuple[str, ...] = HEAVY) -> list[str]:
    """The modules of ``names`` loaded after running ``code`` in a fresh interpreter."""
    probe = (f"{code}\nimport json, sys\n"
             f"sys.__stderr__.write(json.dumps([m for m in {names!r} if m in sys.modules]))")
    done = subprocess.run([sys.executable, "-c", probe], cwd=ROOT, capture_output=True,
                          text=True, check=False)
    return list(json.loads(done.stderr.strip().splitlines()[-1]))


def test_building_the_parser_loads_no_heavy_module() -> None:
    assert _loaded_after("from calib.cli.main import build_parser\nbuild_parser()") == []
    help_code = ("from calib.cli.main import main\n"
                 "try:\n    main(['--help'])\nexcept SystemExit:\n    pass")
    assert _loaded_after(help_code) == []


def test_info_on_a_bundled_log_loads_no_heavy_module() -> None:
    log = ROOT / "datasets" / "omr4_c_circle.mcap"
    assert _loaded_after(f"from calib.cli.main import main\nmain(['info', {str(log)!r}])") == []


def test_the_heavy_modules_still_load_when_a_command_needs_them() -> None:
    """The probe sees them: calibrate's help asks the estimators for their defaults."""
    code = ("from calib.cli.main import main\n"
            "try:\n    main(['calibrate', '--help'])\nexcept SystemExit:\n    pass")
    assert "gtsam" in _loaded_after(code)


def test_deferred_defaults_are_the_estimators(capsys: pytest.CaptureFixture[str]) -> None:
    from calib.estimate import EstimationOptions, NoiseModel

    opts, noise = EstimationOptions(), NoiseModel()
    args = build_parser().parse_args(["calibrate", "x.mcap", "-o", "c.yaml"])
    assert args.slip == noise.slip_sigma and is_default(args.slip)
    assert args.mocap_sigma_mm == pytest.approx(noise.sigma_pos_m * 1e3)
    assert args.mocap_sigma_deg == noise.sigma_yaw_deg and args.window_s == opts.window_s
    assert args.loss == opts.loss and args.max_iterations == opts.solver.max_iterations
    assert args.gyro_noise is None and args.gyro_step is None
    given = build_parser().parse_args(["calibrate", "x.mcap", "-o", "c.yaml", "--slip",
                                       str(noise.slip_sigma), "--window-s", "3"])
    assert given.slip == noise.slip_sigma and not is_default(given.slip)
    assert given.window_s == 3.0
    with pytest.raises(SystemExit):
        main(["calibrate", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"default {noise.slip_sigma:g}" in text
    assert f"relative white wheel slip per {noise.slip_tau_s * 1e3:g} ms" in text
    assert f"default {noise.gyro_sigma_radps:g}" in text
    with pytest.raises(SystemExit) as exc:
        main(["calibrate", "x.mcap", "-o", "c.yaml", "--loss", "nope"])
    assert exc.value.code == 2


def test_power_and_export_defaults(capsys: pytest.CaptureFixture[str]) -> None:
    from calib import export
    from sim import power

    args = build_parser().parse_args(["power", "--robot", "omr4", "-o", "d"])
    assert args.target_speed == power.TARGET_SPEED_MPS
    assert args.target_accel == power.TARGET_ACCEL_MPS2
    args = build_parser().parse_args(["export", "c.yaml", "--to", "x", "-o", "p.yaml"])
    assert args.controller_name == export.DEFAULT_CONTROLLER_NAME
    with pytest.raises(SystemExit):
        main(["export", "--help"])
    assert ", ".join(export.TARGETS) in " ".join(capsys.readouterr().out.split())


def test_lazy_packages_load_a_module_on_first_use() -> None:
    names = ("sim.sensors", "calib.io", "calib.odometry.ekf", "filterpy")
    assert _loaded_after("import sim, calib.odometry, sim.trajectories", names) == []
    assert _loaded_after("import sim\nsim.simulate_run", names) == ["sim.sensors"]
    import sim

    assert "simulate_run" in dir(sim) and "exciting" in sim.__all__
    with pytest.raises(AttributeError, match="module 'sim' has no attribute 'nope'"):
        sim.nope  # noqa: B018
