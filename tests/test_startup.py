"""First contact: building the parser (``omnical --help``) and ``omnical info`` load no heavy
module (``info`` on a bag no rosbags type store, on a CSV or OptiOdom log no bag reader at all,
and neither the other subcommands); the deferred defaults of the subcommands are the libraries'
own. ``benchmarks/bench_startup.py`` measures the CPU time."""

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
#: What ``omnical info`` needs for no log: the other subcommands, PyYAML (no robot file is
#: read), numpy.ma (numpy.median imports it), the mcap library (rosbags reads the bag, the
#: ``omnical`` record is found through the summary) and rosbags' type stores (ROS 2 Humble's
#: loads every older store too).
NOT_FOR_INFO = ("calib.cli.calibrate", "calib.cli.odom", "calib.report", "sim", "yaml",
                "numpy.ma", "mcap.writer", "mcap.reader", "rosbags.typesys.stores.ros2_humble",
                "rosbags.typesys.stores.ros2_foxy")
#: The bag readers, which a CSV or OptiOdom log does not need (nor the plug-in lookup's
#: importlib.metadata, which rosbags' MCAP storage imports).
BAG_READERS = ("calib.io.mcap_io", "rosbags.highlevel", "rosbags.rosbag2", "importlib.metadata")
#: Bundled logs ``info`` is measured on: a bag and an OptiOdom run (CSV).
BAG = ROOT / "datasets" / "omr4_c_circle.mcap"
OPTIODOM_RUN = (ROOT / "datasets" / "optiodom-omni3" / "square" / "221220201934"
                / "221220201934_run-01.csv")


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


def _info(log: Path) -> str:
    return f"from calib.cli.main import main\nmain(['info', {str(log)!r}])"


def test_info_on_a_bundled_log_loads_no_heavy_module() -> None:
    assert _loaded_after(_info(BAG)) == []
    # Nor another subcommand, the plug-ins or a type store: the bag brings its definitions.
    assert _loaded_after(_info(BAG), NOT_FOR_INFO + BAG_READERS) == list(BAG_READERS)
    # (numpy.ma may load there: with the session's robot the motion checks take quantiles.)
    csv_not = tuple(m for m in NOT_FOR_INFO if m != "numpy.ma")
    assert _loaded_after(_info(OPTIODOM_RUN), HEAVY + csv_not + BAG_READERS) == []


def test_the_type_store_loads_when_a_bag_is_written(tmp_path: Path) -> None:
    out = tmp_path / "c.mcap"
    code = f"from calib.cli.main import main\nmain(['convert', {str(BAG)!r}, '-o', {str(out)!r}])"
    writing = ("mcap.writer", *NOT_FOR_INFO[-2:])  # and the type stores
    assert _loaded_after(code, writing) == list(writing)
    assert out.stat().st_size > 0


def test_the_deferred_type_store_is_the_humble_store() -> None:
    from rosbags.typesys import Stores, get_typestore

    from calib.io import ros_types

    humble = get_typestore(Stores.ROS2_HUMBLE)
    assert ros_types.typestore() is ros_types.typestore() is ros_types.TYPESTORE
    assert ros_types.typestore().fielddefs == humble.fielddefs
    # What AnyReader is given: it reads fielddefs only for a bag without definitions.
    assert ros_types.DEFAULT_TYPESTORE.fielddefs is ros_types.typestore().fielddefs
    with pytest.raises(AttributeError, match="no attribute 'NOPE'"):
        ros_types.NOPE  # noqa: B018


@pytest.mark.parametrize("summary", [True, False])
def test_the_omnical_record_is_read_without_the_mcap_library(tmp_path: Path,
                                                              summary: bool) -> None:
    """Through the summary's metadata index as the mcap library reads it; a file without a
    summary is scanned by that library, as before."""
    from mcap.reader import make_reader
    from mcap.writer import IndexType, Writer

    from calib.io.mcap_record import read_record as _read_record
    from calib.io.mcap_record import summary_metadata as _summary_metadata

    with BAG.open("rb") as fh:
        record = next(r.metadata for r in make_reader(fh).iter_metadata() if r.name == "omnical")
    with BAG.open("rb") as fh:
        assert _summary_metadata(fh, BAG.stat().st_size, "omnical") == record
    path = tmp_path / "r.mcap"
    with path.open("wb") as fh:
        options = {} if summary else {"index_types": IndexType.NONE, "repeat_channels": False,
                                      "repeat_schemas": False, "use_statistics": False,
                                      "use_summary_offsets": False}
        w = Writer(fh, **options)
        w.start(profile="ros2", library="test")
        w.add_metadata("other", {"k": "v"})
        w.add_metadata("omnical", record)
        w.finish()
    assert _read_record(path) == _read_record(BAG) is not None
    with path.open("rb") as fh:
        if not summary:
            with pytest.raises(LookupError):
                _summary_metadata(fh, path.stat().st_size, "omnical")
            return
        assert _summary_metadata(fh, path.stat().st_size, "nope") is None
    data = bytearray(path.read_bytes())
    data[-28:-20] = b"\xff" * 8  # the footer's summary start: no record, the main read says why
    path.write_bytes(bytes(data))
    assert _read_record(path) is None


def test_a_named_subcommand_builds_a_parser_with_it_alone() -> None:
    from calib.cli.main import command_word

    assert command_word(["info", "x.mcap"]) == "info"
    assert command_word(["--help"]) is None and command_word([]) is None

    def commands(parser: object) -> list[str]:
        sub = next(a for a in parser._subparsers._group_actions)  # type: ignore[attr-defined]
        return sorted(sub.choices)

    everything = commands(build_parser())
    assert {"info", "calibrate", "simulate", "validate"} <= set(everything)
    assert commands(build_parser("info")) == ["info"]
    assert commands(build_parser("simulate")) == ["simulate"]  # a plug-in alone
    assert commands(build_parser("nope")) == everything  # the error lists the choices
    assert _loaded_after("from calib.cli.main import build_parser\nbuild_parser('info')",
                         NOT_FOR_INFO) == []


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
