"""A user's files are never at risk: the classes of :mod:`calib.files`, each with a test.

- names read from files become one safe path component (hypothesis over arbitrary strings);
- an :class:`~calib.files.Outputs` transaction checks every output before the work, writes all
  outputs or none (an exception or Ctrl-C in the block, a failing rename in the commit), never
  writes over an input or into an input log folder, keeps the permissions of what it replaces,
  merges into an existing folder without touching other files, and works for 255-byte names.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from calib.errors import InputError
from calib.files import (
    MAX_COMPONENT_BYTES,
    STAGE_PREFIX,
    Outputs,
    atomic_write,
    is_within,
    safe_component,
    same_file,
)

# ---------------------------------------------------------------------- names


@settings(max_examples=500, deadline=None)
@given(st.text(max_size=400))
def test_safe_component_is_one_component_inside_the_folder(name: str) -> None:
    out = safe_component(name)
    assert out and out not in (".", "..")
    assert "/" not in out and "\\" not in out and "\x00" not in out
    assert not out.startswith(".")
    assert len(out.encode("utf-8")) <= MAX_COMPONENT_BYTES
    base = Path("/srv/out")
    joined = base / out
    assert joined.parent == base and joined.name == out
    assert os.path.normpath(joined) == str(joined)
    assert safe_component(out) == out  # idempotent


@given(st.from_regex(r"[A-Za-z0-9_][A-Za-z0-9_.\-]{0,40}", fullmatch=True))
def test_safe_component_keeps_ordinary_names(name: str) -> None:
    assert safe_component(name) == name


@pytest.mark.parametrize(("name", "expected"), [
    ("../../x", "_.._x"), ("/abs/x", "_abs_x"), ("..", "run"), (".", "run"), ("", "run"),
    ("a\x00b", "a_b"), ("C:\\temp\\x", "C:_temp_x"), ("  .hidden ", "hidden"),
    ("\ud800bad", "?bad"),
])
def test_safe_component_examples(name: str, expected: str) -> None:
    assert safe_component(name) == expected


def test_same_file_and_is_within(tmp_path: Path) -> None:
    a = tmp_path / "a.txt"
    a.write_text("x")
    link = tmp_path / "link.txt"
    link.symlink_to(a)
    hard = tmp_path / "hard.txt"
    os.link(a, hard)
    assert same_file(a, link) and same_file(a, hard)
    assert same_file(tmp_path / "new", tmp_path / "." / "new")
    assert not same_file(a, tmp_path / "b.txt")
    (tmp_path / "run").mkdir()
    assert is_within(tmp_path / "run" / "x.csv", tmp_path / "run")
    assert is_within(tmp_path / "run", tmp_path / "run")
    assert not is_within(tmp_path / "runs", tmp_path / "run")


# ---------------------------------------------------------------------- atomic_write


def test_atomic_write_keeps_permissions_and_uses_short_temp_names(tmp_path: Path) -> None:
    target = tmp_path / "c.yaml"
    target.write_text("old")
    target.chmod(0o640)
    seen = []
    with atomic_write(target) as fh:
        seen = [p.name for p in tmp_path.iterdir() if p.name != "c.yaml"]
        fh.write("new")
    assert target.read_text() == "new"
    assert stat.S_IMODE(target.stat().st_mode) == 0o640
    assert len(seen) == 1 and seen[0].startswith(STAGE_PREFIX) and len(seen[0]) <= 20


def test_atomic_write_takes_a_255_byte_name(tmp_path: Path) -> None:
    target = tmp_path / ("n" * 250 + ".yaml")
    with atomic_write(target) as fh:
        fh.write("x")
    assert target.read_text() == "x"


# ---------------------------------------------------------------------- transactions


def test_outputs_commit_every_file_together(tmp_path: Path) -> None:
    with Outputs() as out:
        a = out.file(tmp_path / "cal.yaml")
        rep = out.folder(tmp_path / "report")
        assert a.name == "cal.yaml" and a.parent.name.startswith(STAGE_PREFIX)
        a.write_text("calibration")
        (rep / "summary.json").write_text("{}")
        (rep / "plots").mkdir()
        (rep / "plots" / "p.png").write_bytes(b"png")
        assert not (tmp_path / "cal.yaml").exists() and not (tmp_path / "report").exists()
    assert (tmp_path / "cal.yaml").read_text() == "calibration"
    assert (tmp_path / "report" / "plots" / "p.png").read_bytes() == b"png"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.yaml", "report"]


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_outputs_write_nothing_on_an_exception_or_ctrl_c(tmp_path: Path,
                                                         exc: BaseException) -> None:
    old = tmp_path / "cal.yaml"
    old.write_text("previous")
    report = tmp_path / "report"
    report.mkdir()
    (report / "summary.json").write_text("previous summary")
    with pytest.raises(type(exc)), Outputs() as out:
        out.file(old).write_text("new calibration")
        half = out.folder(report)
        (half / "summary.json").write_text("half a rep")
        raise exc
    assert old.read_text() == "previous"
    assert (report / "summary.json").read_text() == "previous summary"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.yaml", "report"]
    assert [p.name for p in report.iterdir()] == ["summary.json"]


def test_a_failing_rename_puts_every_earlier_target_back(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    first, second = tmp_path / "a.yaml", tmp_path / "b.yaml"
    first.write_text("old a")
    second.write_text("old b")
    real_replace = os.replace
    calls = []

    def failing_replace(src: str | os.PathLike[str], dst: str | os.PathLike[str]) -> None:
        calls.append(Path(dst).name)
        if Path(dst) == second:
            raise OSError(28, "No space left on device", str(dst))
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="No space left"), Outputs() as out:
        out.file(first).write_text("new a")
        out.file(second).write_text("new b")
    monkeypatch.setattr(os, "replace", real_replace)
    assert "a.yaml" in calls and "b.yaml" in calls
    assert first.read_text() == "old a" and second.read_text() == "old b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.yaml", "b.yaml"]


def test_replacing_keeps_permissions_and_a_new_file_follows_umask(tmp_path: Path) -> None:
    old = tmp_path / "cal.yaml"
    old.write_text("old")
    old.chmod(0o600)
    mask = os.umask(0o022)
    try:
        with Outputs() as out:
            out.file(old).write_text("new")
            out.file(tmp_path / "fresh.yaml").write_text("x")
    finally:
        os.umask(mask)
    assert old.read_text() == "new"
    assert stat.S_IMODE(old.stat().st_mode) == 0o600
    assert stat.S_IMODE((tmp_path / "fresh.yaml").stat().st_mode) == 0o644


def test_a_255_byte_output_name_works(tmp_path: Path) -> None:
    name = "é" * 100 + "x" * 50 + ".yaml"  # 255 bytes in UTF-8
    assert len(name.encode()) == 255
    with Outputs() as out:
        out.file(tmp_path / name).write_text("x")
        out.folder(tmp_path / ("d" * 255))
    assert (tmp_path / name).read_text() == "x"
    assert (tmp_path / ("d" * 255)).is_dir()


def test_merging_into_an_existing_folder_leaves_other_files_alone(tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / "mine.txt").write_text("keep me")
    (folder / "summary.json").write_text("old")
    with Outputs() as out:
        staged = out.folder(folder)
        (staged / "summary.json").write_text("new")
    assert (folder / "mine.txt").read_text() == "keep me"
    assert (folder / "summary.json").read_text() == "new"
    assert sorted(p.name for p in folder.iterdir()) == ["mine.txt", "summary.json"]


def test_the_current_folder_can_be_an_output_folder(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    with Outputs() as out:
        (out.folder(".") / "power.csv").write_text("x")
    assert (tmp_path / "power.csv").read_text() == "x"
    assert [p.name for p in tmp_path.iterdir()] == ["power.csv"]


@pytest.mark.parametrize(("setup", "kind", "pattern"), [
    (lambda t: t / "missing" / "x.yaml", "file", r"missing/x.yaml: the output folder .*missing "
                                                  r"does not exist"),
    (lambda t: (t / "d").mkdir() or t / "d", "file", r"/d: is a folder; expected a file name"),
    (lambda t: (t / "f").write_text("") or t / "f", "folder", r"/f: exists and is not a folder"),
    (lambda t: (t / "ro").mkdir(mode=0o555) or t / "ro" / "x.yaml", "file",
     r"ro/x.yaml: the output folder .*ro is read-only"),
    (lambda t: (t / "lock.yaml").write_text("") or (t / "lock.yaml").chmod(0o444)
     or t / "lock.yaml", "file", r"lock.yaml: is read-only; not replacing it"),
])
def test_bad_output_paths_are_refused_before_any_work(tmp_path: Path, setup, kind: str,
                                                      pattern: str) -> None:
    target = setup(tmp_path)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    with pytest.raises(InputError, match=pattern), Outputs() as out:
        getattr(out, kind)(target)
        pytest.fail("the declaration must refuse the path")
    assert sorted(p.name for p in tmp_path.rglob("*")) == before


def test_no_output_is_an_input_or_inside_an_input_log_folder(tmp_path: Path) -> None:
    log = tmp_path / "run.mcap"
    log.write_bytes(b"log")
    alias = tmp_path / "alias.mcap"
    alias.symlink_to(log)
    run = tmp_path / "RUN"
    run.mkdir()
    (run / "encoders.csv").write_text("t,a\n")
    guard = {"protect_files": [log, run / "encoders.csv"], "protect_folders": [run]}
    for target, kind, pattern in [
        (log, "file", "is an input of this command"),
        (alias, "file", "is an input of this command"),
        (run, "folder", "is the input log folder"),
        (run / "sub", "folder", "is inside the input log folder"),
        (run / "encoders.csv", "file", "is an input"),
    ]:
        with pytest.raises(InputError, match=pattern), Outputs(**guard) as out:
            getattr(out, kind)(target)
    assert log.read_bytes() == b"log" and (run / "encoders.csv").read_text() == "t,a\n"
    # A folder output that would put a file on an input is refused at the commit, before any
    # rename: nothing is written.
    with pytest.raises(InputError, match="is an input"), Outputs(**guard) as out:
        staged = out.folder(tmp_path)
        (staged / "run.mcap").write_bytes(b"overwritten")
        (staged / "other.txt").write_text("x")
    assert log.read_bytes() == b"log" and not (tmp_path / "other.txt").exists()


def test_two_outputs_may_not_collide(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="named as two outputs"), Outputs() as out:
        out.file(tmp_path / "a.yaml")
        out.file(tmp_path / "." / "a.yaml")
    with pytest.raises(InputError, match="lies inside another output"), Outputs() as out:
        out.folder(tmp_path / "rep")
        out.file(tmp_path / "rep" / "a.yaml")
    assert list(tmp_path.iterdir()) == []


def test_messages_name_the_users_path_not_the_staged_one(tmp_path: Path) -> None:
    target = tmp_path / "cal.yaml"
    with pytest.raises(InputError) as info, Outputs() as out:
        staged = out.file(target)
        raise InputError(f"{staged}: cannot encode")
    assert str(info.value) == f"{target}: cannot encode"
    with pytest.raises(InputError) as info2, Outputs() as out:
        staged = out.folder(tmp_path / "rep")
        (staged / "missing" / "x.png").write_text("x")
    assert str(tmp_path / "rep" / "missing" / "x.png") in str(info2.value)
    assert STAGE_PREFIX not in str(info2.value)
    assert list(tmp_path.iterdir()) == []
