"""Which log format a path holds: :func:`detect_format` and :data:`FORMATS`.

The tests look at what is on disk, in this order: a folder with ``metadata.yaml`` is a rosbag2
bag, one with an OptiOdom ``<id>_metadata.csv`` an OptiOdom session, one with ``encoders.csv`` a
CSV run; a file starting with the MCAP magic (or named ``.mcap``) is MCAP, one starting with the
SQLite header (or named ``.db3``) a rosbag2 storage file, an ``<id>_run-NN.csv`` an OptiOdom run
and any other ``.csv`` a CSV encoders file. The file-name patterns and magic bytes are the
format modules' own constants.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from pathlib import Path

from calib._typing import PathLike
from calib.errors import LogError, LogFormatError
from calib.io.csv_io import ENCODERS, IMU, RECORD
from calib.io.optiodom import METADATA_FILE, RUN_FILE
from calib.io.records import MCAP_MAGIC

__all__ = ["FORMATS", "ROSBAG2_METADATA", "SQLITE_MAGIC", "bags_in", "detect_format", "expand_logs",
           "log_footprint"]

#: Formats :func:`detect_format` tells apart.
FORMATS = ("mcap", "rosbag2", "optiodom", "csv")

#: The file that makes a folder a rosbag2 bag.
ROSBAG2_METADATA = "metadata.yaml"

#: The header of an SQLite file (rosbag2's ``.db3`` storage).
SQLITE_MAGIC = b"SQLite format 3\x00"


def detect_format(path: PathLike) -> str:
    """The log format of ``path``: one of :data:`FORMATS`.

    Parameters
    ----------
    path : path-like
        A ``.mcap`` (or ``.db3``) file, a rosbag2 folder (``metadata.yaml``), an OptiOdom session
        folder or run file, a CSV folder (``encoders.csv``) or an encoders CSV file.

    Returns
    -------
    str

    Raises
    ------
    LogError
        If the path does not exist.
    LogFormatError
        If it is empty or none of the formats.
    """
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file or folder")
    if p.is_dir():
        if (p / ROSBAG2_METADATA).is_file():
            return "rosbag2"
        if any(METADATA_FILE.match(f.name) for f in p.iterdir()):
            return "optiodom"
        if (p / ENCODERS).is_file():
            return "csv"
        if any(RUN_FILE.match(f.name) for f in p.iterdir()):
            raise LogFormatError(
                f"{p}: OptiOdom run files but no <id>_metadata.csv; an OptiOdom session folder "
                "needs its metadata file (ngear, encRes, Li, Di, ...)"
            )
        raise LogFormatError(
            f"{p}: not a log folder: expected metadata.yaml (rosbag2), <id>_metadata.csv "
            "(OptiOdom session), encoders.csv (CSV), or bags (.mcap or .db3 files, rosbag2 "
            "folders) in it"
        )
    if p.stat().st_size == 0:
        raise LogFormatError(f"{p}: empty file; expected an MCAP file, a CSV or an OptiOdom run")
    with p.open("rb") as fh:
        head = fh.read(16)
    if head.startswith(MCAP_MAGIC) or p.suffix == ".mcap":
        return "mcap"
    if head.startswith(SQLITE_MAGIC) or p.suffix == ".db3":
        return "rosbag2"
    if RUN_FILE.match(p.name):
        return "optiodom"
    if p.suffix.lower() == ".csv":
        return "csv"
    if p.suffix.lower() in (".tum", ".txt"):
        raise LogFormatError(
            f"{p}: a TUM file holds only ground truth; give the encoders.csv (or its folder) and "
            "this file as --ground-truth"
        )
    raise LogFormatError(
        f"{p}: unknown log format: expected .mcap, .db3, a rosbag2 folder, an OptiOdom session "
        "folder or run file, or a CSV folder with encoders.csv"
    )


def bags_in(folder: PathLike) -> list[Path]:
    """The bags a folder holds that is not itself a log: its ``.mcap`` and ``.db3`` files and
    its rosbag2 subfolders (``metadata.yaml``), sorted by name; empty for anything else."""
    p = Path(folder)
    if not p.is_dir() or (p / ROSBAG2_METADATA).is_file() or (p / ENCODERS).is_file() or any(
            METADATA_FILE.match(f.name) for f in p.iterdir()):
        return []
    return sorted(f for f in p.iterdir()
                  if (f.is_file() and f.suffix in (".mcap", ".db3"))
                  or (f.is_dir() and (f / ROSBAG2_METADATA).is_file()))


def expand_logs(paths: PathLike | Iterable[PathLike]) -> list[Path]:
    """The logs of ``paths``, a folder of bags (:func:`bags_in`) replaced by its bags.

    Parameters
    ----------
    paths : path-like or iterable of path-like

    Returns
    -------
    list of Path
        In the order given, each folder's bags sorted by name; other paths as they are (their
        format is :func:`detect_format`'s to judge).
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Path] = []
    for path in paths:
        out += bags_in(path) or [Path(path)]
    return out


def log_footprint(path: PathLike) -> tuple[list[Path], list[Path]]:
    """The files a reader of ``path`` reads, and the log folders they belong to.

    A command must never write over these (:class:`calib._files.Outputs` protects them): a log
    folder (rosbag2 bag, OptiOdom session, CSV run folder with ``encoders.csv``) is protected
    whole, since a new file in it can change what it reads as; a bare CSV encoders file brings
    the TUM, ``imu.csv`` and ``omnical.json`` beside it; an OptiOdom run file its session
    folder; an MCAP or ``.db3`` file inside a bag the bag folder.

    Parameters
    ----------
    path : path-like
        A log as :func:`detect_format` takes it; a path that does not exist gives nothing.

    Returns
    -------
    files : list of Path
    folders : list of Path
    """
    p = Path(path)
    if not p.exists():
        return [], []
    if p.is_dir():
        return [], [p]
    folder = p.parent if str(p.parent) else Path(".")
    if (folder / ROSBAG2_METADATA).is_file() or RUN_FILE.match(p.name) or p.name == ENCODERS:
        return [p], [folder]
    if p.suffix.lower() == ".csv":
        beside = [folder / f"{p.stem}.tum", *folder.glob("*.tum"), folder / IMU, folder / RECORD]
        return [p, *(f for f in beside if f.is_file())], []
    return [p], []
