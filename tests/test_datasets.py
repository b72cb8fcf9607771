"""The bundled datasets: every file matches the manifest, and a run made again is the same bytes."""

from __future__ import annotations

import shutil
from dataclasses import replace

import pytest
import yaml

from calib.errors import InputError
from calib.io import read_log
from calib.robot import Calibration, Robot
from sim.datasets import (
    DATASETS,
    MANIFEST,
    DataFile,
    Manifest,
    RealDataset,
    check_files,
    main,
    regenerate,
    sha256_file,
    simulate_argv,
)

#: The whole dataset folder, synthetic logs and the bundled real data.
MAX_TOTAL_BYTES = 5 * 2**20


@pytest.fixture(scope="module")
def manifest() -> Manifest:
    return Manifest.read()


def test_every_file_matches_the_manifest(manifest) -> None:
    assert check_files(manifest) == []
    total = sum(p.stat().st_size for p in DATASETS.rglob("*") if p.is_file())
    assert total < MAX_TOTAL_BYTES
    assert {r.role for r in manifest.runs} == {"calibration", "held-out"}
    assert len({r.seed for r in manifest.runs}) == len(manifest.runs)  # one seed per run
    assert len({r.command.split("--trajectory ")[1].split()[0] for r in manifest.runs}) >= 3


def test_logs_are_what_their_commands_say(manifest) -> None:
    nominal = Robot.nominal_omr4()
    for run in manifest.runs:
        truth = Calibration.from_yaml(DATASETS / run.truth)
        assert truth.robot.name == "omr4-truth" and truth.fit["source"] == "simulated truth"
        log = read_log(DATASETS / run.log, nominal)
        argv = run.argv
        duration = float(argv[argv.index("--duration") + 1])
        assert log.name == run.name
        assert log.duration == pytest.approx(duration)
        assert log.has_ground_truth
        assert (log.gyro_t.size > 0) == ("--gyro" in argv)
    held_out = manifest.by_role("held-out")
    assert held_out and all("--gyro" in r.argv for r in held_out)  # the EKF's run


def test_the_smallest_run_made_again_is_byte_identical(manifest, tmp_path) -> None:
    run = manifest.smallest()
    files = regenerate(run, tmp_path)
    assert files == list(run.files)
    for f in run.files:
        assert (tmp_path / f.path).read_bytes() == (DATASETS / f.path).read_bytes()
    # The comparison can fail: another seed gives other bytes.
    other = replace(run, command=run.command.replace(f"--seed {run.seed}",
                                                     f"--seed {run.seed + 1000}"),
                    seed=run.seed + 1000)
    assert regenerate(other, tmp_path / "other")[0].sha256 != run.files[0].sha256


def test_a_changed_file_is_reported(manifest, tmp_path) -> None:
    run = manifest.smallest()
    owner = next(r for r in manifest.runs if run.truth in [f.path for f in r.files])
    small = Manifest((owner, run) if owner is not run else (run,))
    for f in (f for r in small.runs for f in r.files):
        shutil.copy(DATASETS / f.path, tmp_path / f.path)
    small.write(tmp_path / "MANIFEST.yaml")
    assert main(["--check", "--manifest", str(tmp_path / "MANIFEST.yaml")]) == 0
    log = tmp_path / run.log
    data = bytearray(log.read_bytes())
    data[len(data) // 2] ^= 0xFF
    log.write_bytes(bytes(data))
    (tmp_path / "stray.mcap").write_bytes(b"x")
    problems = check_files(small, tmp_path)
    assert problems == [f"{run.log}: SHA-256 {sha256_file(log)}, manifest {run.files[0].sha256}",
                        "stray.mcap: not in the manifest"]
    assert main(["--check", "--manifest", str(tmp_path / "MANIFEST.yaml")]) == 1
    log.unlink()
    assert f"{run.log}: missing" in check_files(small, tmp_path)


def test_the_real_data_folder_is_listed_whole_with_its_licence(manifest, tmp_path) -> None:
    (real,) = manifest.real
    assert real.name == real.folder == "optiodom-omni3"
    assert "MIT" in real.licence and "sousarbarb/optiodom" in real.source
    paths = [f.path for f in real.files]
    assert paths == real.stored(DATASETS)  # every file of the folder, nothing else
    assert {"optiodom-omni3/LICENSE", "optiodom-omni3/README.md"} <= set(paths)
    assert real.total_bytes < 2 * 2**20

    # A changed, a missing and a stray file are reported; the folder is not "not in the manifest".
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "a.csv").write_text("1\n")
    (tmp_path / "r" / "b.csv").write_text("2\n")
    small = Manifest((), real=(RealDataset.of("r", "r", "d", "s", "MIT", tmp_path),))
    assert [f.path for f in small.real[0].files] == ["r/a.csv", "r/b.csv"]
    assert check_files(small, tmp_path) == []
    small.write(tmp_path / "MANIFEST.yaml")
    assert Manifest.read(tmp_path / "MANIFEST.yaml") == small
    (tmp_path / "r" / "a.csv").write_text("3\n")
    (tmp_path / "r" / "b.csv").unlink()
    (tmp_path / "r" / "sub").mkdir()
    (tmp_path / "r" / "sub" / "c.csv").write_text("4\n")
    assert check_files(small, tmp_path) == [
        f"r/a.csv: SHA-256 {sha256_file(tmp_path / 'r' / 'a.csv')}, "
        f"manifest {small.real[0].files[0].sha256}",
        "r/b.csv: missing", "r/sub/c.csv: not in the manifest"]
    bad = replace(small.real[0], files=(DataFile("elsewhere/a.csv", 2, "0" * 64),))
    with pytest.raises(InputError, match="not inside r/"):
        bad.check()


def test_manifest_entries_are_checked(tmp_path) -> None:
    doc = yaml.safe_load(MANIFEST.read_text())
    entry = doc["runs"][0]
    bad = [
        ({"seed": entry["seed"] + 1}, "seed"),
        ({"command": entry["command"].replace("-o ", "-o sub/")}, "file name inside"),
        ({"command": entry["command"].replace("omnical simulate", "omnical calibrate")},
         "must start with 'omnical simulate'"),
        ({"role": "training"}, "role"),
        ({"files": entry["files"][:1]}, "but the command writes"),
    ]
    for change, message in bad:
        doc2 = dict(doc, runs=[dict(entry, **change)])
        path = tmp_path / "MANIFEST.yaml"
        path.write_text(yaml.safe_dump(doc2))
        with pytest.raises(InputError, match=message):
            Manifest.read(path)
    path.write_text("format: something-else\n")
    with pytest.raises(InputError, match="not a dataset manifest"):
        Manifest.read(path)


def test_commands_are_placed_in_the_output_and_input_folders(manifest, tmp_path) -> None:
    run = next(r for r in manifest.runs if "--truth" in r.argv)
    argv = simulate_argv(run, tmp_path / "out")
    assert argv[0] == "simulate"
    assert argv[argv.index("-o") + 1] == str(tmp_path / "out" / run.log)
    assert argv[argv.index("--truth") + 1] == str(DATASETS / run.truth)  # not remade there yet
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / run.truth).write_text("x")
    argv = simulate_argv(run, tmp_path / "out")
    assert argv[argv.index("--truth") + 1] == str(tmp_path / "out" / run.truth)
    assert DataFile.of(DATASETS, run.log) == run.files[0]


def test_readme_lists_every_run_with_its_command(manifest) -> None:
    text = (DATASETS / "README.md").read_text(encoding="utf-8")
    for run in manifest.runs:
        assert f"| `{run.name}` | {run.role} |" in text
        assert f"`{run.command}`" in text
    for source in ("Sousa et al. 2022", "MIT licence", "../shared/datasets/optiodom-omni3/"):
        assert source in text
