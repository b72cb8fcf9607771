"""Output files: written whole or not at all, all of a command's outputs or none, never an input.

API
---
``atomic_write(path, mode="w")``
    A context manager that writes one file through a temporary file beside it and renames it
    into place only if the block succeeds; an existing file keeps its permissions.
``Outputs(protect_files=(), protect_folders=())``
    The transaction of one command: every output is declared first (:meth:`Outputs.file`,
    :meth:`Outputs.folder`), which checks the path before any work starts and returns a staged
    path beside the target that the writers write to. Leaving the ``with`` block renames every
    staged file into place; an exception (``KeyboardInterrupt`` included) removes everything
    staged and leaves the previous outputs untouched.
``safe_component(name)``
    A name read from a file (a run name) as one safe path component.
``same_file(a, b)`` / ``is_within(path, folder)`` / ``resolved(path)``
    Path identity (``st_dev``/``st_ino`` when both exist, else resolved paths) and containment;
    a symbolic-link loop is bad input naming the path, wherever a path is resolved.
``display_path(path)``
    A path for messages and files: bytes that are not UTF-8 shown as ``\\xNN``.

Temporary names are short (:data:`STAGE_PREFIX` + 8 characters + :data:`STAGE_SUFFIX`, 17 in
all), so a target name of the file system's full 255 bytes still works: the staged file keeps the
target's own name inside a staging folder beside it.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from types import TracebackType
from typing import IO

from calib._typing import PathLike
from calib.errors import InputError, OmnicalError

__all__ = [
    "STAGE_PREFIX",
    "STAGE_SUFFIX",
    "Outputs",
    "atomic_write",
    "display_path",
    "is_within",
    "resolved",
    "safe_component",
    "same_file",
]

#: Prefix and suffix of every temporary file and staging folder omnical creates.
STAGE_PREFIX = ".omn-"
STAGE_SUFFIX = ".tmp"

#: Longest component :func:`safe_component` returns, in UTF-8 bytes (room for a prefix and a
#: suffix such as ``OUT_<name>.mcap`` within the usual 255-byte limit).
MAX_COMPONENT_BYTES = 200

_UNSAFE = re.compile(r"[\x00-\x1f\x7f/\\]")
_LEADING = re.compile(r"^[\s.]+")


# ============================================================================ names and paths
def safe_component(name: object, *, fallback: str = "run",
                   max_bytes: int = MAX_COMPONENT_BYTES) -> str:
    """``name`` as a single path component that stays inside the folder it is joined to.

    Separators (``/``, ``\\``), NUL and other control characters become ``_``; leading dots and
    surrounding blanks are dropped (no ``.``, ``..`` or hidden names); characters UTF-8 cannot
    hold become ``?``; the result is cut to ``max_bytes`` UTF-8 bytes on a character boundary.
    An ordinary name (letters, digits, ``-``, ``_``, inner dots) comes back unchanged.

    Parameters
    ----------
    name : object
        Usually a run name read from a log; anything else is turned into its ``str``.
    fallback : str
        What an empty result becomes (it must itself be a safe component).
    max_bytes : int
        Upper bound of the result's UTF-8 length, at least 1.

    Returns
    -------
    str
        Non-empty, not ``.`` or ``..``, without separators or NUL.
    """
    text = _UNSAFE.sub("_", str(name))
    text = text.encode("utf-8", "replace").decode("utf-8")
    text = _LEADING.sub("", text).rstrip()
    raw = text.encode("utf-8")[: max(1, int(max_bytes))]
    text = raw.decode("utf-8", "ignore").rstrip()
    return text or fallback


def resolved(path: PathLike) -> Path:
    """``path`` with its symbolic links resolved (the part that exists; the rest as given).

    Raises
    ------
    InputError
        If resolving meets a symbolic-link loop (or the system refuses to resolve it), naming
        the path.
    """
    p = Path(path)
    loop = InputError(f"{p}: a symbolic-link loop (too many levels of symbolic links); not a "
                      "usable path")
    try:
        out = p.resolve()
        os.stat(p)
    except RuntimeError:  # Python before 3.13: "Symlink loop from ..."
        raise loop from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise loop from None
        if exc.errno not in (errno.ENOENT, errno.ENOTDIR):
            raise InputError(f"{p}: cannot resolve the path ({exc.strerror or exc})") from None
    return out


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether two paths name the same file or folder.

    Both existing: same device and inode (hard links, symbolic links and other spellings
    count as the same). Otherwise: the same resolved path (:func:`resolved`, which names a
    symbolic-link loop as bad input).
    """
    pa, pb = Path(a), Path(b)
    try:
        sa, sb = pa.stat(), pb.stat()
    except OSError:
        return resolved(pa) == resolved(pb)
    return (sa.st_dev, sa.st_ino) == (sb.st_dev, sb.st_ino)


def is_within(path: PathLike, folder: PathLike) -> bool:
    """Whether ``path`` is ``folder`` or lies below it (symbolic links resolved)."""
    p, f = resolved(path), resolved(folder)
    return p == f or f in p.parents


def display_path(path: PathLike) -> str:
    """``path`` as text any stream or UTF-8 file takes: bytes that are not UTF-8 (which Python
    holds as surrogates) are shown as ``\\xNN`` escapes."""
    text = os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


# ============================================================================ single files
def _new_file_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextlib.contextmanager
def atomic_write(path: PathLike, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside ``path``; rename it over ``path`` only if the block succeeds.

    Parameters
    ----------
    path : path-like
        Final file name; its folder must exist.
    mode : {"w", "wb"}
        Text or binary.

    Yields
    ------
    file object
        The temporary file (``.omn-XXXXXXXX.tmp``); on an exception it is removed and ``path``
        is left untouched. A replaced file keeps its permission bits; a new one gets those
        :func:`open` would give it.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    try:
        keep = stat.S_IMODE(target.stat().st_mode)
    except OSError:
        keep = _new_file_mode()
    try:
        fd, tmp = tempfile.mkstemp(prefix=STAGE_PREFIX, suffix=STAGE_SUFFIX, dir=folder)
    except OSError as exc:
        raise InputError(f"{target}: cannot write into the folder {folder} "
                         f"({exc.strerror or exc})") from None
    try:
        os.chmod(tmp, keep)
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if exc.filename not in (None, tmp, str(target)):
            raise  # another file's error, raised inside the block
        # The disk filled up, or the file system refused: name the file the user knows.
        raise InputError(f"{target}: {exc.strerror or exc}; nothing was written") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


# ============================================================================ transactions
@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back (delivered after the block) in the main thread."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(
            signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _writable(path: Path) -> bool:
    """Writable for us and not read-only by its permission bits (which root would ignore)."""
    try:
        mode = path.stat().st_mode
    except OSError:
        return False
    return os.access(path, os.W_OK | (os.X_OK if path.is_dir() else 0)) and bool(mode & 0o222)


class _Staged:
    """One declared output: its target, kind, staging folder and staged path."""

    def __init__(self, target: Path, kind: str, stage: Path, path: Path) -> None:
        self.target, self.kind, self.stage, self.path = target, kind, stage, path


class Outputs:
    """All outputs of one command, staged beside their targets and committed together.

    Use as a context manager: declare every output with :meth:`file` or :meth:`folder` before
    the work (each declaration checks its path and fails with :class:`InputError` naming it),
    let the writers write to the returned staged paths, and leave the block: the staged files
    are renamed into place (:meth:`commit`). An exception in the block, ``KeyboardInterrupt``
    included, removes every staged file (:meth:`abort`) and leaves the targets as they were.

    Parameters
    ----------
    protect_files : iterable of path-like
        Inputs of the command: no output may be, or be written over, one of them.
    protect_folders : iterable of path-like
        Input log folders (a CSV run, an OptiOdom session, a rosbag2 bag): no output may be one
        or lie inside one.

    Notes
    -----
    The commit renames (``os.replace``) within each target's folder, with SIGINT and SIGTERM
    held back. A file it replaces keeps its permission bits, and is kept as a hard link (or
    renamed aside) until every rename has succeeded, so a failing rename puts every earlier
    target back. An existing output folder is merged into: files of the same name are
    replaced, other files in it are left alone.
    """

    def __init__(self, protect_files: Iterable[PathLike] = (),
                 protect_folders: Iterable[PathLike] = ()) -> None:
        self._protect_files = [Path(p) for p in protect_files]
        self._protect_folders = [Path(p) for p in protect_folders]
        self._staged: list[_Staged] = []
        self._done = False

    # ---------------------------------------------------------------- declaring
    def file(self, target: PathLike) -> Path:
        """Declare an output file; returns the staged path the writer must write to.

        The staged path has the target's own name, in a staging folder beside the target.

        Raises
        ------
        InputError
            If the target's folder does not exist or is read-only, the target is a folder or
            a read-only file, an input, or declared twice.
        """
        return self._declare(Path(target), "file")

    def folder(self, target: PathLike) -> Path:
        """Declare an output folder (created, or merged into if it exists); returns the staged
        folder the writer must fill.

        Raises
        ------
        InputError
            As :meth:`file`, or if the target exists and is not a folder.
        """
        return self._declare(Path(target), "folder")

    def check(self, target: PathLike, kind: str = "file") -> None:
        """Run the checks of :meth:`file` (``kind="file"``) or :meth:`folder` without staging
        anything: a command's early test of a path it will declare later.

        Raises
        ------
        InputError
            As :meth:`file` and :meth:`folder`.
        """
        if kind not in ("file", "folder"):
            raise ValueError(f"kind must be 'file' or 'folder', got {kind!r}")
        self._check_target(Path(target), kind)

    def _declare(self, target: Path, kind: str) -> Path:
        self._check_target(target, kind)
        # An existing output folder is staged inside itself (same file system, even for a mount
        # point or "."); anything else beside its target.
        inside = kind == "folder" and target.is_dir()
        where = target if inside else (target.parent if str(target.parent) else Path("."))
        try:
            stage = Path(tempfile.mkdtemp(prefix=STAGE_PREFIX, suffix=STAGE_SUFFIX, dir=where))
        except OSError as exc:
            raise InputError(f"{target}: cannot write into the folder {where} "
                             f"({exc.strerror or exc})") from None
        item = _Staged(target, kind, stage, stage / (target.name or "out"))
        self._staged.append(item)
        if kind == "folder":
            item.path.mkdir()
        return item.path

    def _check_target(self, target: Path, kind: str) -> None:
        if self._done:
            raise RuntimeError("this Outputs transaction is already finished")
        resolved(target)  # a symbolic-link loop on the way is bad input, named
        if kind == "file" and target.name in ("", ".", ".."):
            raise InputError(f"{target}: not a usable file name")
        for other in self._staged:
            if same_file(other.target, target):
                raise InputError(f"{target}: named as two outputs of one command")
            if (other.kind == "folder" and is_within(target, other.target)) or (
                    kind == "folder" and is_within(other.target, target)):
                raise InputError(f"{target}: lies inside another output, {other.target}")
        parent = target.parent if str(target.parent) else Path(".")
        if not parent.is_dir():
            what = "is not a folder" if parent.exists() else "does not exist"
            raise InputError(f"{target}: the output folder {parent} {what}")
        if target.is_dir() and kind == "file":
            raise InputError(f"{target}: is a folder; expected a file name")
        if target.exists() and not target.is_dir() and kind == "folder":
            raise InputError(f"{target}: exists and is not a folder; expected a folder")
        where = target if kind == "folder" and target.is_dir() else parent
        if not _writable(where):
            raise InputError(f"{target}: the output folder {where} is read-only")
        if target.is_file() and not _writable(target):
            raise InputError(f"{target}: is read-only; not replacing it")
        self._check_not_input(target)

    def _check_not_input(self, final: Path) -> None:
        for p in self._protect_files:
            if same_file(final, p):
                raise InputError(f"{final}: is an input of this command; refusing to "
                                 "overwrite it")
        for f in self._protect_folders:
            if is_within(final, f):
                where = "is" if same_file(final, f) else "is inside"
                raise InputError(f"{final}: {where} the input log folder {f}; refusing to "
                                 "write into a log")

    # ---------------------------------------------------------------- context manager
    def __enter__(self) -> Outputs:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is None:
            self.commit()
            return
        self.abort()
        if isinstance(exc, (OmnicalError, OSError)):
            renamed = self._user_message(exc)
            if renamed is not None:
                raise renamed from exc

    def _user_message(self, exc: BaseException) -> BaseException | None:
        """The exception again with every staged path replaced by the target the user named;
        None if it names no staged path."""
        text = str(exc)
        if isinstance(exc, OSError) and exc.filename:
            text = f"{exc.filename}: {exc.strerror or exc}"
        elif isinstance(exc, OSError) and self._staged:
            # No file named (a full disk seen by a writer's own buffer): name the outputs.
            names = ", ".join(str(item.target) for item in self._staged)
            return InputError(f"{names}: {exc.strerror or exc} while writing; nothing was "
                              "written")
        new = text
        for item in self._staged:
            new = new.replace(str(item.path), str(item.target))
            new = new.replace(str(item.stage), str(item.target.parent))
        if new == text:
            return None
        if isinstance(exc, OSError):
            return InputError(f"{new}; nothing was written")
        try:
            return type(exc)(new)
        except TypeError:
            return InputError(new)

    # ---------------------------------------------------------------- finishing
    def abort(self) -> None:
        """Remove every staged file and staging folder; the targets are left as they were."""
        with _signals_held():
            for item in self._staged:
                shutil.rmtree(item.stage, ignore_errors=True)
            self._done = True

    def commit(self) -> list[Path]:
        """Rename every staged output into place, all or none.

        Returns
        -------
        list of Path
            The final path of every file written (outputs a writer did not create are left
            out).

        Raises
        ------
        InputError
            If a staged file would land on an input or on a folder (nothing is renamed).
        OSError
            If a rename fails; the targets renamed before it are put back first.
        """
        if self._done:
            raise RuntimeError("this Outputs transaction is already finished")
        try:
            moves = self._plan()
        except BaseException:
            self.abort()
            raise
        journal: list[tuple[str, Path, Path | None]] = []
        written: list[Path] = []
        with _signals_held():
            try:
                for k, (src, dst, is_dir) in enumerate(moves):
                    self._move(src, dst, is_dir, k, journal)
                    written.extend(_files_below(dst) if is_dir else [dst])
            except BaseException:
                _undo(journal)
                for item in self._staged:
                    shutil.rmtree(item.stage, ignore_errors=True)
                self._done = True
                raise
            for item in self._staged:
                shutil.rmtree(item.stage, ignore_errors=True)
            self._done = True
        return written

    def _plan(self) -> list[tuple[Path, Path, bool]]:
        """(staged, final, whole folder?) renames, checked before any of them is done."""
        moves: list[tuple[Path, Path, bool]] = []
        for item in self._staged:
            if item.kind == "file":
                if item.path.is_dir():
                    raise InputError(f"{item.target}: the writer made a folder; expected a file")
                if item.path.exists():
                    moves.append((item.path, item.target, False))
            else:
                moves.extend(_merge_plan(item.path, item.target))
        for src, dst, is_dir in moves:
            if dst.is_dir() and not is_dir:
                raise InputError(f"{dst}: is a folder; cannot replace it with a file")
            for f in _files_below(src) if is_dir else [src]:
                self._check_not_input(dst / f.relative_to(src) if is_dir else dst)
        return moves

    def _move(self, src: Path, dst: Path, is_dir: bool, k: int,
              journal: list[tuple[str, Path, Path | None]]) -> None:
        if is_dir or not dst.exists():
            os.rename(src, dst)
            journal.append(("created", dst, None))
            return
        os.chmod(src, stat.S_IMODE(dst.stat().st_mode))
        backup = src.parent / f"{STAGE_PREFIX}bak{k}{STAGE_SUFFIX}"
        try:
            os.link(dst, backup)  # the old file stays in place until the rename below
        except OSError:
            os.rename(dst, backup)  # no hard links here: move it aside instead
        journal.append(("replaced", dst, backup))
        os.replace(src, dst)


def _merge_plan(staged: Path, target: Path) -> list[tuple[Path, Path, bool]]:
    """Renames that merge the staged folder into ``target`` (whole folders where new)."""
    if not target.exists():
        return [(staged, target, True)]
    if not target.is_dir():
        raise InputError(f"{target}: exists and is not a folder; expected a folder")
    moves: list[tuple[Path, Path, bool]] = []
    for entry in sorted(staged.iterdir()):
        dst = target / entry.name
        if entry.is_dir() and not entry.is_symlink():
            moves.extend(_merge_plan(entry, dst))
        else:
            moves.append((entry, dst, False))
    return moves


def _files_below(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if not p.is_dir())


def _undo(journal: list[tuple[str, Path, Path | None]]) -> None:
    """Put the targets back as they were before the commit (best effort, newest first)."""
    for action, dst, backup in reversed(journal):
        with contextlib.suppress(OSError):
            if action == "created":
                if dst.is_dir() and not dst.is_symlink():
                    shutil.rmtree(dst)
                else:
                    dst.unlink()
            elif action == "replaced" and backup is not None and backup.exists():
                os.replace(backup, dst)
