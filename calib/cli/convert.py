"""``omnical convert IN -o OUT [--robot R] [--format mcap|csv]``: between the log formats.

The output format is ``--format``, else ``mcap`` if OUT ends in ``.mcap``, else ``csv``. Every
run of IN gets its own output (multi-run MCAP files are not written):

- MCAP, ``-o OUT.mcap``: one run is written to ``OUT.mcap``; N runs to ``OUT_<run>.mcap`` each.
- MCAP, ``-o DIR`` (an existing folder or a path ending in ``/``): ``DIR/<run>.mcap`` each.
- CSV, ``-o DIR``: one run fills ``DIR`` (``encoders.csv``, ``groundtruth.tum``, ...); N runs go
  to ``DIR/<run>/`` each.

Run names come from the log (its ``omnical`` record, the OptiOdom run id): they are data, so
each becomes one safe path component (:func:`calib._files.safe_component`) under the output.

The robot gives MCAP joint positions their tick resolution (and the topics); it defaults to the
one an OptiOdom session's metadata implies. The output path is checked against the input before
the input is read (no output may be an input or lie inside the input's log folder), every input
is read and checked before anything is written, and the outputs are written all or none.
"""

from __future__ import annotations

import argparse
import os
from collections.abc import Sequence
from pathlib import Path

from calib._files import safe_component
from calib.cli.common import (
    Progress,
    add_read_options,
    check_outputs,
    command_inputs,
    emit_json,
    guarded_outputs,
    log_read_options,
    robot_for_log,
)
from calib.errors import InputError


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``convert`` subcommand."""
    p = subparsers.add_parser(
        "convert",
        help="convert logs between MCAP, CSV + TUM and OptiOdom (read only)",
        description="Convert a log (MCAP, rosbag2, OptiOdom session or run, CSV) to MCAP or to "
        "CSV + TUM. A session with several runs gives one output per run: OUT_<run>.mcap for "
        "-o OUT.mcap, DIR/<run>.mcap or DIR/<run>/ for a folder.",
    )
    p.add_argument("input", metavar="IN", help="log file or folder")
    p.add_argument("-o", "--output", required=True, metavar="OUT",
                   help="output .mcap file or folder")
    p.add_argument("--format", choices=("mcap", "csv"),
                   help="output format (default: mcap for a .mcap OUT, else csv)")
    add_read_options(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary of what was written")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def output_paths(out: str | os.PathLike[str], run_names: Sequence[str], fmt: str) -> list[Path]:
    """Where each run goes (see the module notes).

    Parameters
    ----------
    out : path-like
        The ``-o`` argument; a trailing separator marks a folder.
    run_names : sequence of str
        As read from the log; each is made one safe path component.
    fmt : {"mcap", "csv"}

    Returns
    -------
    list of Path
        One per run, distinct, each inside ``out`` (or beside it for ``OUT_<run>.mcap``).
    """
    text = os.fspath(out)
    p = Path(text)
    as_dir = text.endswith(("/", os.sep)) or p.is_dir()
    n = len(run_names)
    run_names = [safe_component(name) for name in run_names]
    if fmt == "mcap":
        if as_dir:
            paths = [p / f"{name}.mcap" for name in run_names]
        elif p.suffix != ".mcap":
            raise InputError(f"{p}: MCAP output must end in .mcap or be a folder")
        elif n == 1:
            paths = [p]
        else:
            paths = [p.with_name(f"{p.stem}_{name}.mcap") for name in run_names]
    elif fmt == "csv":
        if p.suffix == ".mcap":
            raise InputError(f"{p}: CSV output is a folder, not a .mcap file")
        paths = [p] if n == 1 else [p / name for name in run_names]
    else:
        raise InputError(f"unknown output format {fmt!r}: expected mcap or csv")
    if len(set(paths)) != len(paths):
        raise InputError(f"runs with the same name {list(run_names)} would overwrite each other")
    return paths


def run(args: argparse.Namespace) -> int:
    """Run ``omnical convert``."""
    from calib.io import read_logs, write_log  # the log readers load when the command runs

    progress = Progress(quiet=args.quiet)
    fmt = args.format or ("mcap" if args.output.endswith(".mcap") else "csv")
    inputs = command_inputs([args.input], (args.robot, args.ground_truth))
    as_dir = args.output.endswith(("/", os.sep)) or Path(args.output).is_dir()
    check_outputs(inputs, [(args.output, "folder" if fmt == "csv" or as_dir else "file")])
    robot = robot_for_log(args, args.input)
    if robot is not None and not args.robot:
        progress.log(f"robot from the OptiOdom metadata: {robot.ticks_per_rev:g} ticks/rev")
    # A conversion keeps every run whole: gaps are split where runs are fitted or evaluated.
    runs = read_logs([args.input], robot, split_gaps=False, **log_read_options(args))
    targets = output_paths(args.output, [r.name for r in runs], fmt)
    if fmt == "mcap" and robot is None:
        unknown = [r.name for r in runs if r.ticks_per_rev is None]
        if unknown:
            raise InputError(
                f"{args.input}: MCAP joint positions need ticks_per_rev, which runs {unknown} do "
                "not carry; pass --robot"
            )
    written = []
    with guarded_outputs(inputs) as out:
        # Runs that go into the folder -o names (DIR/<run>.mcap, DIR/<run>/) stage that folder
        # once; a single run or OUT_<run>.mcap files are staged one by one.
        root = Path(args.output)
        in_root = (fmt == "mcap" and as_dir) or (fmt == "csv" and len(targets) > 1)
        staged_root = out.folder(root) if in_root else None
        for r, target in zip(runs, targets, strict=True):
            if staged_root is not None:
                staged = staged_root / target.relative_to(root)
            else:
                staged = out.folder(target) if fmt == "csv" else out.file(target)
            files = write_log(staged, r, robot, fmt)
            written.append({"run": r.name, "format": fmt, "path": str(target),
                            "files": [str(target / f.relative_to(staged)) if fmt == "csv"
                                      else str(target) for f in files],
                            "encoder_samples": int(r.enc_t.size),
                            "ground_truth_samples": int(r.gt_t.size)})
    for i, item in enumerate(written, start=1):
        progress.log(f"wrote {item['path']} ({i}/{len(runs)})")
    if args.json:
        emit_json({"input": args.input, "outputs": written})
    return 0
