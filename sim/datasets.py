"""The bundled datasets (``datasets/``): their manifest, checksums and regeneration.

``datasets/MANIFEST.yaml`` lists every run: its role (``calibration`` or ``held-out``), the exact
``omnical simulate`` command that made it (run inside ``datasets/``), its seed, the truth file of
the robot behind it, and each file it wrote with its size and SHA-256. The simulator is
byte-deterministic for a command and seed (with the pinned versions of ``constraints.txt``), so
any run can be made again and compared bit for bit.

The manifest's ``real`` list records the bundled real data (a folder each, copied from its
source with its licence): the source, the licence, and every file of the folder with its size
and SHA-256. ``--check`` checks those files too; nothing remakes them (``--update`` records
them as they are).

Command line::

    python -m sim.datasets            # remake every run in datasets/, compare with the manifest
    python -m sim.datasets --check    # only compare the stored files with the manifest
    python -m sim.datasets --update   # remake every run and write the new checksums (and the
                                      # real data folders' files as they are now)
    python -m sim.datasets -o DIR [--only NAME]   # remake into DIR (inputs from datasets/)

Exit code 0 when everything matches, 1 when a file differs from the manifest, 2 bad input.
"""

from __future__ import annotations

import argparse
import hashlib
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath
from typing import Any

import yaml

from calib.cli.main import main as omnical
from calib.errors import InputError, OmnicalError
from calib.files import atomic_write
from calib.types import PathLike
from sim.cli.simulate import truth_path

__all__ = [
    "DATASETS",
    "MANIFEST",
    "MANIFEST_FORMAT",
    "DataFile",
    "DatasetRun",
    "Manifest",
    "RealDataset",
    "check_files",
    "main",
    "regenerate",
    "sha256_file",
    "simulate_argv",
]

#: The repository's dataset folder and its manifest.
DATASETS = Path(__file__).resolve().parents[1] / "datasets"
MANIFEST = DATASETS / "MANIFEST.yaml"
MANIFEST_FORMAT = "omnical-datasets/1"
#: Files of the dataset folder that the manifest does not list.
UNLISTED = ("MANIFEST.yaml", "README.md")
#: Options of ``omnical simulate`` that name an input file (read from the dataset folder).
INPUT_OPTIONS = ("--truth", "--waypoints")
OUTPUT_OPTIONS = ("-o", "--output")
ROLES = ("calibration", "held-out")


def sha256_file(path: PathLike) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass(frozen=True)
class DataFile:
    """One stored file: path relative to the dataset folder, size in bytes, SHA-256."""

    path: str
    bytes: int
    sha256: str

    @classmethod
    def of(cls, folder: PathLike, name: str) -> DataFile:
        """The entry of an existing file ``folder/name``."""
        p = Path(folder) / name
        return cls(name, p.stat().st_size, sha256_file(p))

    def to_dict(self) -> dict[str, Any]:
        """The manifest mapping."""
        return {"path": self.path, "bytes": self.bytes, "sha256": self.sha256}


def _bare_name(value: str, what: str) -> str:
    p = PurePosixPath(value)
    if len(p.parts) != 1 or value in (".", ".."):
        raise InputError(f"manifest: {what} {value!r} must be a file name inside datasets/")
    return value


def _option(argv: Sequence[str], names: Sequence[str]) -> str | None:
    for i, a in enumerate(argv):
        if a in names and i + 1 < len(argv):
            return argv[i + 1]
        for n in names:
            if n.startswith("--") and a.startswith(n + "="):
                return a.split("=", 1)[1]
    return None


@dataclass(frozen=True)
class DatasetRun:
    """One run of the manifest.

    Attributes
    ----------
    name : str
        The log's stem (``omr4_a_exciting``).
    role : {"calibration", "held-out"}
    description : str
    command : str
        The exact ``omnical simulate ...`` command, run inside ``datasets/``.
    seed : int
        The command's ``--seed``.
    truth : str
        The truth file (a calibration file) of the robot behind the run.
    files : tuple of DataFile
        What the command writes: the log, and the truth file when it draws one; empty for a
        run added to the manifest and not made yet (``--update`` makes it).
    """

    name: str
    role: str
    description: str
    command: str
    seed: int
    truth: str
    files: tuple[DataFile, ...]

    @property
    def argv(self) -> list[str]:
        """The command split as a shell would, ``omnical`` first."""
        return shlex.split(self.command)

    @property
    def log(self) -> str:
        """File name of the log (the command's ``-o``)."""
        out = _option(self.argv, OUTPUT_OPTIONS)
        if out is None:
            raise InputError(f"manifest: run {self.name}: the command has no -o/--output")
        return _bare_name(out, "output")

    def outputs(self) -> list[str]:
        """Names of the files the command writes, in the manifest's order."""
        drawn = _option(self.argv, ("--truth",)) is None
        return [self.log] + ([truth_path(self.log).name] if drawn else [])

    @property
    def total_bytes(self) -> int:
        """Size of its files, bytes."""
        return sum(f.bytes for f in self.files)

    def check(self) -> None:
        """Check the entry against its command.

        Raises
        ------
        InputError
            If the command is not ``omnical simulate``, its seed or output differ from the
            entry, a path is not a bare file name, or the files are not what it writes.
        """
        argv = self.argv
        if argv[:2] != ["omnical", "simulate"]:
            raise InputError(f"manifest: run {self.name}: the command must start with "
                             f"'omnical simulate', got {self.command!r}")
        seed = _option(argv, ("--seed",))
        if seed is None or int(seed) != self.seed:
            raise InputError(f"manifest: run {self.name}: seed {self.seed} but the command "
                             f"has --seed {seed}")
        if Path(self.log).stem != self.name:
            raise InputError(f"manifest: run {self.name}: the command writes {self.log}")
        for opt in INPUT_OPTIONS:
            value = _option(argv, (opt,))
            if value is not None:
                _bare_name(value, opt)
        if self.role not in ROLES:
            raise InputError(f"manifest: run {self.name}: role {self.role!r} is not one of "
                             f"{', '.join(ROLES)}")
        if self.files and [f.path for f in self.files] != self.outputs():
            raise InputError(f"manifest: run {self.name}: files {[f.path for f in self.files]} "
                             f"but the command writes {self.outputs()}")

    def to_dict(self) -> dict[str, Any]:
        """The manifest mapping."""
        return {"name": self.name, "role": self.role, "description": self.description,
                "command": self.command, "seed": self.seed, "truth": self.truth,
                "files": [f.to_dict() for f in self.files]}


@dataclass(frozen=True)
class RealDataset:
    """Bundled real data of the manifest: one folder copied from its source, never remade.

    Attributes
    ----------
    name : str
    folder : str
        Its folder inside the dataset folder (a bare name).
    description, source, licence : str
        What it is, where it comes from (paper and repository), its licence (the folder holds
        the licence text).
    files : tuple of DataFile
        Every file of the folder, paths relative to the dataset folder (``folder/...``).
    """

    name: str
    folder: str
    description: str
    source: str
    licence: str
    files: tuple[DataFile, ...]

    @property
    def total_bytes(self) -> int:
        """Size of its files, bytes."""
        return sum(f.bytes for f in self.files)

    def stored(self, root: PathLike = DATASETS) -> list[str]:
        """Paths (relative to ``root``, POSIX) of the files now in its folder, sorted."""
        base = Path(root)
        return sorted(p.relative_to(base).as_posix() for p in (base / self.folder).rglob("*")
                      if p.is_file())

    def check(self) -> None:
        """Check the entry: a bare folder name and every file inside it.

        Raises
        ------
        InputError
            If not.
        """
        _bare_name(self.folder, "real data folder")
        for f in self.files:
            parts = PurePosixPath(f.path).parts
            if parts[0] != self.folder or len(parts) < 2 or ".." in parts:
                raise InputError(f"manifest: real data {self.name}: file {f.path!r} is not "
                                 f"inside {self.folder}/")

    @classmethod
    def of(cls, name: str, folder: str, description: str, source: str, licence: str,
           root: PathLike = DATASETS) -> RealDataset:
        """The entry of a folder as it is now in ``root`` (every file's size and checksum)."""
        entry = cls(name, folder, description, source, licence, ())
        files = tuple(DataFile.of(root, path) for path in entry.stored(root))
        return cls(name, folder, description, source, licence, files)

    def to_dict(self) -> dict[str, Any]:
        """The manifest mapping."""
        return {"name": self.name, "folder": self.folder, "description": self.description,
                "source": self.source, "licence": self.licence,
                "files": [f.to_dict() for f in self.files]}


@dataclass(frozen=True)
class Manifest:
    """The manifest: runs in order (a run may read the truth an earlier one drew), and the
    bundled real data."""

    runs: tuple[DatasetRun, ...]
    notes: str = ""
    real: tuple[RealDataset, ...] = ()

    @classmethod
    def read(cls, path: PathLike = MANIFEST) -> Manifest:
        """Read and check ``MANIFEST.yaml``.

        Raises
        ------
        InputError
            If the file is unreadable, not this format, or an entry is inconsistent.
        """
        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as exc:
            raise InputError(f"{p}: cannot read the dataset manifest ({exc})") from exc
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            raise InputError(f"{p}: not a dataset manifest (format: {MANIFEST_FORMAT})")
        runs = []
        try:
            for r in data["runs"]:
                files = tuple(DataFile(str(f["path"]), int(f["bytes"]), str(f["sha256"]))
                              for f in r.get("files") or ())
                runs.append(DatasetRun(str(r["name"]), str(r["role"]), str(r["description"]),
                                       str(r["command"]), int(r["seed"]), str(r["truth"]),
                                       files))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{p}: malformed run entry ({exc!r})") from exc
        real = []
        try:
            for d in data.get("real") or ():
                files = tuple(DataFile(str(f["path"]), int(f["bytes"]), str(f["sha256"]))
                              for f in d["files"])
                real.append(RealDataset(str(d["name"]), str(d["folder"]), str(d["description"]),
                                        str(d["source"]), str(d["licence"]), files))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"{p}: malformed real data entry ({exc!r})") from exc
        for run in runs:
            run.check()
        for r in real:
            r.check()
        names = [r.name for r in runs] + [r.name for r in real]
        if len(set(names)) != len(names):
            raise InputError(f"{p}: run names repeat: {names}")
        return cls(tuple(runs), str(data.get("notes", "")), tuple(real))

    def write(self, path: PathLike = MANIFEST) -> None:
        """Write the manifest (whole or not at all)."""
        doc: dict[str, Any] = {"format": MANIFEST_FORMAT, "notes": self.notes,
                               "runs": [r.to_dict() for r in self.runs]}
        if self.real:
            doc["real"] = [r.to_dict() for r in self.real]
        with atomic_write(Path(path)) as fh:
            yaml.safe_dump(doc, fh, sort_keys=False, width=100, allow_unicode=True)

    def run(self, name: str) -> DatasetRun:
        """The run called ``name``.

        Raises
        ------
        InputError
            If there is none.
        """
        for r in self.runs:
            if r.name == name:
                return r
        raise InputError(f"no dataset run {name!r}: expected one of "
                         + ", ".join(r.name for r in self.runs))

    def smallest(self) -> DatasetRun:
        """The run with the fewest bytes."""
        return min(self.runs, key=lambda r: r.total_bytes)

    def by_role(self, role: str) -> list[DatasetRun]:
        """The runs of one role, in manifest order."""
        return [r for r in self.runs if r.role == role]


def _check_listed(root: Path, f: DataFile) -> str | None:
    p = root / f.path
    if not p.is_file():
        return f"{f.path}: missing"
    got = DataFile.of(root, f.path)
    if got.bytes != f.bytes:
        return f"{f.path}: {got.bytes} bytes, manifest {f.bytes}"
    if got.sha256 != f.sha256:
        return f"{f.path}: SHA-256 {got.sha256}, manifest {f.sha256}"
    return None


def check_files(manifest: Manifest, folder: PathLike = DATASETS) -> list[str]:
    """Compare the files in ``folder`` with the manifest.

    Returns
    -------
    list of str
        One line per problem (missing file, other size or checksum, file not in the
        manifest); empty when everything matches.
    """
    root = Path(folder)
    problems = []
    listed = {f.path for r in manifest.runs for f in r.files}
    for run in manifest.runs:
        if not run.files:
            problems.append(f"{run.name}: not made yet (python -m sim.datasets --update)")
        problems += [line for f in run.files if (line := _check_listed(root, f)) is not None]
    for r in manifest.runs:
        if r.truth not in listed:
            problems.append(f"{r.name}: truth file {r.truth} is not in the manifest")
    for real in manifest.real:
        problems += [line for f in real.files if (line := _check_listed(root, f)) is not None]
        problems += [f"{name}: not in the manifest" for name in real.stored(root)
                     if name not in {f.path for f in real.files}]
    folders = {r.folder for r in manifest.real}
    for p in sorted(root.iterdir()):
        if (p.name not in listed and p.name not in UNLISTED and p.name not in folders
                and not p.name.startswith(".")):
            problems.append(f"{p.name}: not in the manifest")
    return problems


def simulate_argv(run: DatasetRun, out_dir: PathLike, in_dir: PathLike = DATASETS) -> list[str]:
    """The run's command as arguments of :func:`calib.cli.main.main`, with paths placed.

    The output (``-o``) goes into ``out_dir``; an input (``--truth``, ``--waypoints``) is read
    from ``out_dir`` if an earlier run wrote it there, else from ``in_dir``.
    """
    argv = run.argv[1:]
    out, src = Path(out_dir), Path(in_dir)
    placed = []
    k = 0
    while k < len(argv):
        a = argv[k]
        name, _, inline = a.partition("=")
        if name in OUTPUT_OPTIONS + INPUT_OPTIONS and (inline or k + 1 < len(argv)):
            value = inline or argv[k + 1]
            where = out if name in OUTPUT_OPTIONS or (out / value).is_file() else src
            placed += [name, str(where / value)]
            k += 1 if inline else 2
            continue
        placed.append(a)
        k += 1
    return placed


def regenerate(run: DatasetRun, out_dir: PathLike, in_dir: PathLike = DATASETS) -> list[DataFile]:
    """Run the run's command into ``out_dir`` and return the files it wrote.

    Parameters
    ----------
    run : DatasetRun
    out_dir : path-like
        Created if missing.
    in_dir : path-like
        Where inputs not yet in ``out_dir`` are read (the bundled truth files).

    Returns
    -------
    list of DataFile
        The outputs with their new sizes and checksums (compare with ``run.files``).

    Raises
    ------
    InputError
        If the command fails.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    code = omnical([*simulate_argv(run, out, in_dir), "--quiet"])
    if code != 0:
        raise InputError(f"dataset run {run.name}: '{run.command}' exited with {code}")
    return [DataFile.of(out, name) for name in run.outputs()]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim.datasets``: remake or check the bundled datasets (module notes)."""
    ap = argparse.ArgumentParser(prog="python -m sim.datasets", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--check", action="store_true", help="only check the stored files")
    mode.add_argument("--update", action="store_true",
                      help="remake in datasets/ and write the new sizes and checksums")
    ap.add_argument("-o", "--output", metavar="DIR", help="remake into DIR instead of datasets/")
    ap.add_argument("--only", metavar="NAME", action="append", help="only this run (repeatable)")
    ap.add_argument("--manifest", default=str(MANIFEST), help="manifest file (default: ours)")
    args = ap.parse_args(argv)
    try:
        manifest = Manifest.read(args.manifest)
        folder = Path(args.manifest).parent
        if args.check:
            problems = check_files(manifest, folder)
            for line in problems:
                print(line)
            print(f"{len(manifest.runs)} runs, "
                  f"{sum(r.total_bytes for r in manifest.runs)} bytes; "
                  f"{len(manifest.real)} real data folder(s), "
                  f"{sum(r.total_bytes for r in manifest.real)} bytes: "
                  + ("all files match" if not problems else f"{len(problems)} problem(s)"))
            return 1 if problems else 0
        if args.update and args.output:
            raise InputError("--update rewrites datasets/ itself; it takes no -o")
        out = Path(args.output) if args.output else folder
        runs = [manifest.run(n) for n in args.only] if args.only else list(manifest.runs)
        remade: dict[str, tuple[DataFile, ...]] = {}
        differ = 0
        for run in runs:
            files = tuple(regenerate(run, out, folder))
            remade[run.name] = files
            for k, new in enumerate(files):
                old = run.files[k] if run.files else None
                same = new == old
                differ += not same
                print(f"{new.path:<32} {new.bytes:>9} bytes  "
                      + ("matches" if same else "new" if old is None
                         else f"DIFFERS (manifest {old.sha256[:12]})"))
        if args.update:
            manifest = Manifest(tuple(DatasetRun(r.name, r.role, r.description, r.command,
                                                 r.seed, r.truth, remade.get(r.name, r.files))
                                      for r in manifest.runs), manifest.notes,
                                tuple(RealDataset.of(r.name, r.folder, r.description, r.source,
                                                     r.licence, folder) for r in manifest.real))
            manifest.write(args.manifest)
            print(f"wrote {args.manifest}")
            return 0
        return 1 if differ else 0
    except OmnicalError as exc:
        sys.stderr.write(f"sim.datasets: error: {exc}\n")
        return exc.exit_code


if __name__ == "__main__":
    sys.exit(main())
