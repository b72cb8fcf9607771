"""The results folder: its batch record and resume fingerprint, one row file per robot written
atomically, and the gathered table (``results.parquet``, ``results.csv`` without pyarrow)."""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import calib
from calib.errors import InputError
from calib.files import atomic_write
from calib.json_types import to_json_types
from calib.types import (
    PathLike,
)
from sim.validation.robots import one_line
from sim.validation.scenario import Scenario

if TYPE_CHECKING:
    from sim.validation.scheduling import Task

try:  # the columnar results file; CSV without it
    import pyarrow as pa
    import pyarrow.parquet as pq
except ImportError:  # pragma: no cover - pyarrow is installed with the dist extra
    pa = pq = None  # type: ignore[assignment]


def row_file_name(point: int, robot: int) -> str:
    """The row file of robot ``robot`` of sweep point ``point``: ``pPPP-rRRRRRR.json``."""
    return f"p{point:03d}-r{robot:06d}.json"


#: Files of a results folder.
ROBOTS_DIR = "robots"
BATCH_FILE = "batch.json"
SUMMARY_FILE = "summary.json"
RESULTS_PARQUET = "results.parquet"
RESULTS_CSV = "results.csv"


def code_fingerprint() -> str:
    """A short hash of the source of the ``calib`` and ``sim`` packages (their ``.py`` files).

    A results folder records it: rows that another version of the estimators, the noise model
    or the simulator computed are not comparable with new ones, so ``--resume`` refuses to mix
    them.
    """
    digest = hashlib.sha256()
    for root in (Path(str(calib.__file__)).parent, Path(__file__).resolve().parents[1]):
        for path in sorted(root.rglob("*.py")):
            digest.update(path.relative_to(root.parent).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _batch_record(scenario: Scenario, seed: int) -> dict[str, Any]:
    return {"scenario": scenario.as_dict(), "seed": seed, "code": code_fingerprint()}


def prepare_results_dir(results_dir: PathLike, scenario: Scenario, seed: int,
                        resume: bool) -> set[str]:
    """Create or check a results folder; the names of the robot files already in it.

    Raises
    ------
    InputError
        If the folder is not empty and ``resume`` is false; if ``resume`` is true and the folder
        was made by another scenario, seed or version of the code (:func:`code_fingerprint`);
        if it is a file.
    """
    out = Path(results_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: is a file; expected a results folder")
    record = _batch_record(scenario, seed)
    if out.is_dir() and not resume and unstarted_batch(out):
        remove_new_batch(out, created=False)  # a batch killed before its first robot
    if out.is_dir() and any(out.iterdir()):
        if not resume:
            raise InputError(f"{out}: results folder is not empty; pass --resume to continue "
                             "its batch, or choose a new folder")
        try:
            stored = json.loads((out / BATCH_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise InputError(f"{out}: not a validate results folder (no readable {BATCH_FILE}: "
                             f"{one_line(exc)})") from None
        if not isinstance(stored, dict) or not isinstance(stored.get("scenario"), dict):
            raise InputError(f"{out / BATCH_FILE}: not the record of a validate batch (expected "
                             "a mapping with its scenario, seed and code); start a new results "
                             "folder")
        if stored.get("seed") != seed:
            raise InputError(f"{out}: --resume with seed {seed}, but the batch was started with "
                             f"seed {stored.get('seed')}")
        if stored.get("code") != record["code"]:
            was = stored.get("code") or "an older omnical that did not record it"
            raise InputError(f"{out}: --resume with another version of omnical (code "
                             f"{record['code']}, the batch's {was}): its rows and new ones would "
                             "not be comparable; start a new results folder")
        if stored.get("scenario") != to_json_types(record["scenario"]):
            diff = sorted(k for k, v in record["scenario"].items()
                          if stored.get("scenario", {}).get(k) != to_json_types(v))
            raise InputError(f"{out}: --resume with a different scenario than the stored one "
                             f"(differs in {', '.join(diff) or 'its fields'})")
        robots = out / ROBOTS_DIR
        return {p.name for p in robots.glob("p*-r*.json")} if robots.is_dir() else set()
    try:
        (out / ROBOTS_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create results folder ({exc.strerror or exc})") from None
    with atomic_write(out / BATCH_FILE) as fh:
        json.dump(to_json_types(record), fh, indent=2)
    return set()


def write_row(results_dir: PathLike, task: Task, row: Mapping[str, Any]) -> Path:
    """Write one robot's row atomically as ``robots/<task file>`` (non-finite values as null)."""
    path = Path(results_dir) / ROBOTS_DIR / task.file_name
    with atomic_write(path) as fh:
        json.dump(to_json_types(dict(row), nonfinite="null"), fh, allow_nan=False)
    return path


def read_row(path: PathLike) -> dict[str, Any]:
    """One robot's row file, checked: a JSON mapping whose ``point`` and ``robot`` are those of
    its file name (:attr:`Task.file_name`).

    Raises
    ------
    InputError
        For a file that is unreadable, truncated, empty or of another shape, naming it (delete
        it to compute that robot again).
    """
    p = Path(path)
    try:
        row = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{p}: not a readable robot row ({one_line(exc)}); delete it to "
                         "compute that robot again") from None
    ok = isinstance(row, dict) and all(
        isinstance(row.get(k), int) and not isinstance(row.get(k), bool) and row[k] >= 0
        for k in ("point", "robot"))
    if not ok or p.name != row_file_name(row["point"], row["robot"]):
        raise InputError(f"{p}: not the row of robot file {p.name} (expected a mapping with "
                         "its point and robot); delete it to compute that robot again")
    return row


def read_rows(results_dir: PathLike) -> list[dict[str, Any]]:
    """Every robot row of a results folder (:func:`read_row`), ordered by point then robot."""
    rows = [read_row(p) for p in (Path(results_dir) / ROBOTS_DIR).glob("p*-r*.json")]
    return sorted(rows, key=lambda r: (r["point"], r["robot"]))


def row_failed(row: Mapping[str, Any]) -> bool:
    """Whether any model of the row did not give a reliable estimate."""
    return any(v != "ok" for k, v in row.items() if k.endswith("_status"))


def columns_of(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Column names in first-seen order over the rows."""
    cols: dict[str, None] = {}
    for r in rows:
        cols.update(dict.fromkeys(r))
    return list(cols)


def write_table(results_dir: PathLike, rows: Sequence[Mapping[str, Any]]) -> Path:
    """The rows as one columnar file: ``results.parquet`` (pyarrow) or ``results.csv``.

    Missing and non-finite values are nulls (NaN in pandas); status and reason columns are
    strings, every other column a float64 or int64.
    """
    cols = columns_of(rows)
    data = {c: [r.get(c) for r in rows] for c in cols}
    if pa is not None and pq is not None:
        types = {c: pa.string() if c.endswith(("_status", "_reason")) else
                 pa.int64() if c in ("point", "robot", "seed") else pa.float64() for c in cols}
        table = pa.table({c: pa.array(v, type=types[c]) for c, v in data.items()})
        path = Path(results_dir) / RESULTS_PARQUET
        with atomic_write(path, "wb") as fh:
            pq.write_table(table, fh)
        return path
    path = Path(results_dir) / RESULTS_CSV
    with atomic_write(path) as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in rows:
            w.writerow(["" if r.get(c) is None else r.get(c) for c in cols])
    return path


def read_table(path: PathLike) -> dict[str, list[Any]]:
    """A results file (Parquet or CSV) as columns of Python values (None for missing)."""
    p = Path(path)
    if p.suffix == ".parquet":
        if pq is None:
            raise InputError(f"{p}: reading Parquet needs pyarrow")
        return dict(pq.read_table(p).to_pydict())
    with p.open(encoding="utf-8", newline="") as fh:
        reader = csv.DictReader(fh)
        out: dict[str, list[Any]] = {c: [] for c in reader.fieldnames or []}
        for r in reader:
            for c, v in r.items():
                out[c].append(None if v == "" else v)
        return out


def timing_column(name: str) -> bool:
    """Whether a column holds wall-clock timings (the only ones that differ between reruns)."""
    return name.startswith("seconds_")


def unstarted_batch(out: Path) -> bool:
    """Whether ``out`` holds only what :func:`prepare_results_dir` writes before the first
    robot (its record and an empty ``robots/``, as a batch killed by SIGKILL leaves them)."""
    names = {p.name for p in out.iterdir() if not p.name.startswith(".omn-")}
    robots = out / ROBOTS_DIR
    return names == {BATCH_FILE, ROBOTS_DIR} and robots.is_dir() and not any(robots.iterdir())


def remove_new_batch(out: Path, created: bool) -> None:
    """Remove what :func:`prepare_results_dir` made in a new results folder (its record and the
    empty ``robots/``; the folder too if this batch created it), when no robot is done."""
    robots = out / ROBOTS_DIR
    if robots.is_dir() and not any(robots.iterdir()):
        with contextlib.suppress(OSError):
            robots.rmdir()
    if not robots.exists():
        with contextlib.suppress(OSError):
            (out / BATCH_FILE).unlink()
        for stray in out.glob(".omn-*.tmp"):
            with contextlib.suppress(OSError):
                stray.unlink()
    if created:
        with contextlib.suppress(OSError):
            out.rmdir()
