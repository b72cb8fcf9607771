"""Memory and size budgets: work a user sizes is refused before it starts if it cannot fit.

Every size a user can set (a duration, a rate, a count, a step), in a flag or in a file, is
turned by the capability that uses it into the memory its work needs, and checked here before
any of that work starts (:func:`check_memory`): a refusal is bad input, one line naming both
sizes, instead of a machine that swaps until the kernel kills the program.

API
---
``available_memory()``
    Bytes this process may still allocate: the least of the system's available memory, the
    room under a cgroup v2 limit and the room under the address-space limit (``RLIMIT_AS``).
``check_memory(needed_bytes, what)``
    :class:`calib.errors.InputError` if ``needed_bytes`` exceeds :func:`available_memory`.
``check_count(value, limit, what)``
    :class:`calib.errors.InputError` for a count beyond a capability's own limit.
``format_bytes(n)``
    ``"1.5 GiB"``.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from calib.errors import InputError

__all__ = ["available_memory", "check_count", "check_memory", "format_bytes"]


#: Address space kept free under ``RLIMIT_AS`` for the libraries a command maps after its
#: size checks: the commands import the estimators, readers and plotting on first use
#: (:mod:`calib._lazy`), and scipy, filterpy or pyarrow each take 60-180 MB of address space
#: when they load (measured).
LIBRARY_RESERVE = 256 * 2**20


def _address_space_room() -> int | None:
    """Bytes left under this process's soft ``RLIMIT_AS``, if it has one, less
    :data:`LIBRARY_RESERVE`."""
    try:
        import resource
    except ImportError:  # pragma: no cover - not on POSIX
        return None
    soft, _hard = resource.getrlimit(resource.RLIMIT_AS)
    if soft == resource.RLIM_INFINITY or soft < 0:
        return None
    used = 0
    with contextlib.suppress(OSError, ValueError, IndexError):
        pages = int(Path("/proc/self/statm").read_text().split()[0])
        used = pages * os.sysconf("SC_PAGE_SIZE")
    return max(int(soft) - used - LIBRARY_RESERVE, 0)


def available_memory() -> int | None:
    """Bytes of memory this process may still allocate, if the system says.

    The smallest of ``MemAvailable`` (``/proc/meminfo``, else ``os.sysconf`` free pages), the
    room left under a cgroup v2 memory limit, and the room left under the address-space limit
    (``ulimit -v``, ``RLIMIT_AS``; less :data:`LIBRARY_RESERVE`).
    """
    avail: int | None = None
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    avail = int(line.split()[1]) * 1024
                    break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    rooms = []
    try:
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        used = int(Path("/sys/fs/cgroup/memory.current").read_text().strip())
        if limit != "max":
            rooms.append(max(int(limit) - used, 0))
    except (OSError, ValueError):
        pass
    room = _address_space_room()
    if room is not None:
        rooms.append(room)
    for r in rooms:
        avail = r if avail is None else min(avail, r)
    return avail


def format_bytes(n: float) -> str:
    """``n`` bytes in KiB, MiB, GiB or TiB, three digits."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n / 1024:.3g} KiB"


def check_memory(needed_bytes: float, what: str) -> None:
    """Refuse work that will not fit in memory, before it starts.

    Parameters
    ----------
    needed_bytes : float
        What the work needs (an estimate on the safe side).
    what : str
        The work, for the message (``"a 3600 s run"``).

    Raises
    ------
    InputError
        If ``needed_bytes`` exceeds the memory available (:func:`available_memory`), naming
        both sizes.
    """
    avail = available_memory()
    if not needed_bytes < float("inf") or (avail is not None and needed_bytes > avail):
        room = "unknown" if avail is None else format_bytes(avail)
        need = "unbounded" if not needed_bytes < float("inf") else format_bytes(needed_bytes)
        raise InputError(f"{what} needs about {need} of memory, more than the {room} "
                         "available")


def check_count(value: float, limit: float, what: str) -> None:
    """Refuse a count (robots, runs, evaluations) beyond ``limit``.

    Raises
    ------
    InputError
        If ``value`` exceeds ``limit``, naming both.
    """
    if not value <= limit:
        raise InputError(f"{what} must be at most {limit:g}, got {value:g}")
