"""The batch's tasks and where they run: in process, a process pool or a Dask cluster
(:func:`execute`); sizes checked before the first robot; progress."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any, TextIO

from calib.budget import check_count, check_memory
from calib.errors import InputError, OmnicalError
from sim.validation.robots import model_key, one_line, run_robot
from sim.validation.scenario import MAX_ROBOTS, MAX_TASKS, Scenario
from sim.validation.store import row_file_name

try:  # --scheduler (the dist extra)
    import distributed
except ImportError:  # pragma: no cover
    distributed = None  # type: ignore[assignment]


# ---------------------------------------------------------------------------- the batch
@dataclass(frozen=True)
class Task:
    """One robot of one sweep point of a batch."""

    point: int
    sweep_value: float | None
    scenario: Scenario
    robot: int

    @property
    def file_name(self) -> str:
        """The robot's row file under ``RESULTS_DIR/robots/`` (:func:`row_file_name`)."""
        return row_file_name(self.point, self.robot)


def batch_tasks(scenario: Scenario, n_robots: int) -> list[Task]:
    """Every robot of every sweep point, point-major.

    Raises
    ------
    InputError
        For more than :data:`MAX_ROBOTS` robots a point or :data:`MAX_TASKS` in all (checked
        before any task is built).
    """
    check_batch_size(scenario, n_robots)
    return [Task(k, value, point, i) for k, (value, point) in enumerate(scenario.points)
            for i in range(n_robots)]


def check_batch_size(scenario: Scenario, n_robots: int) -> None:
    """Refuse a batch of more than :data:`MAX_ROBOTS` robots a point or :data:`MAX_TASKS` tasks.

    Raises
    ------
    InputError
    """
    check_count(n_robots, MAX_ROBOTS, "robots (per sweep point)")
    check_count(n_robots * len(scenario.points), MAX_TASKS,
                f"robots times sweep points ({len(scenario.points)})")


#: Memory of one robot of a batch, measured (peak resident size of ``validate --workers 1``,
#: 30-150 s runs at 100-400 Hz, then rounded up by about half): per ground-truth sample and per
#: encoder sample of the calibration and held-out runs, per second of simulated motion (the
#: 1 kHz integration), and the interpreter with numpy, scipy and gtsam loaded.
BYTES_PER_MOCAP_SAMPLE = 4096
BYTES_PER_ENCODER_SAMPLE = 1024
BYTES_PER_SIMULATED_S = 16 * 1024
BYTES_PER_PROCESS = 400 * 2**20


def robot_memory(scenario: Scenario) -> float:
    """Bytes one robot of ``scenario`` needs at the most (the largest over its sweep points),
    without the :data:`BYTES_PER_PROCESS` of the process that computes it."""
    need = 0.0
    for _, point in scenario.points:
        seconds = point.duration_s + point.held_out_s
        need = max(need, seconds * (point.mocap_rate_hz * BYTES_PER_MOCAP_SAMPLE
                                    + point.encoder_rate_hz * BYTES_PER_ENCODER_SAMPLE
                                    + BYTES_PER_SIMULATED_S))
    return need


def check_batch_memory(scenario: Scenario, n_tasks: int, workers: int) -> None:
    """Refuse a batch whose robots would not fit in this machine's memory, before it starts.

    Each of ``min(workers, n_tasks)`` local worker processes holds one robot at a time (and a
    process of its own beyond the first).

    Raises
    ------
    InputError
        Naming the need and the memory available (:func:`calib.budget.check_memory`).
    """
    procs = max(1, min(int(workers), int(n_tasks)))
    need = procs * robot_memory(scenario) + (procs - 1) * BYTES_PER_PROCESS
    check_memory(need, f"one robot of scenario {scenario.name!r} "
                       f"({procs} at a time)" if procs > 1 else
                 f"one robot of scenario {scenario.name!r}")


def run_task(task: Task, seed: int) -> dict[str, Any]:
    """One task's row: :func:`run_robot` plus ``point`` and ``sweep_value``; a robot whose
    simulation or evaluation fails (an :class:`OmnicalError`) is a row of its reason."""
    head: dict[str, Any] = {"point": task.point, "sweep_value": task.sweep_value}
    try:
        return {**head, **run_robot(task.scenario, seed, task.robot)}
    except OmnicalError as exc:
        out = {**head, "robot": task.robot, "seed": seed}
        for m in task.scenario.models:
            out[f"{model_key(m)}_status"] = "failed"
            out[f"{model_key(m)}_reason"] = f"{type(exc).__name__}: {one_line(exc)}"
        return out


class BatchProgress:
    """A progress bar on ``stream`` (stderr) with robots done, time per robot and time left.

    On a terminal the bar is redrawn in place; otherwise a line is written every 5 % of the
    batch. ``quiet`` silences it.
    """

    def __init__(self, total: int, done: int = 0, stream: TextIO | None = None,
                 quiet: bool = False, width: int = 30) -> None:
        self.total, self.done, self.start_done = total, done, done
        self.stream = stream if stream is not None else sys.stderr
        self.quiet, self.width = quiet, width
        self.failed = 0
        self.t0 = time.perf_counter()
        self._last_step = -1

    def line(self) -> str:
        """The bar as text: ``[####....] 12/200 robots, 1 failed, 3.4 s/robot, ~11 min left``."""
        frac = self.done / self.total if self.total else 1.0
        bar = "#" * round(frac * self.width)
        text = f"validate: [{bar:<{self.width}}] {self.done}/{self.total} robots"
        if self.failed:
            text += f", {self.failed} failed"
        new = self.done - self.start_done
        if new > 0:
            per = (time.perf_counter() - self.t0) / new
            left = per * (self.total - self.done)
            text += f", {per:.2f} s/robot, about {_duration(left)} left"
        return text

    def advance(self, failed: bool = False) -> None:
        """One more robot done."""
        self.done += 1
        self.failed += int(failed)
        if self.quiet:
            return
        if self.stream.isatty():
            self.stream.write("\r" + self.line())
            if self.done == self.total:
                self.stream.write("\n")
        else:
            step = int(20 * self.done / max(self.total, 1))
            if step != self._last_step or self.done == self.total:
                self._last_step = step
                self.stream.write(self.line() + "\n")
        self.stream.flush()


def _duration(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


#: Seconds to wait for a Dask scheduler to answer before the batch is refused.
CONNECT_TIMEOUT_S = 5.0
#: Address schemes of a Dask scheduler omnical can reach (TLS needs a security configuration
#: that omnical does not take; ``inproc://`` lives in one process only).
SCHEDULER_SCHEMES = ("tcp",)


def parse_scheduler(text: str) -> tuple[str, int | str]:
    """``local:K`` as ``("local", K)``, an address ``tcp://HOST:PORT`` as ``("address", it)``.

    Raises
    ------
    InputError
        For anything else: another scheme (``tls://`` needs a security configuration,
        ``inproc://`` is one process's own, ``http://`` is the dashboard, not the scheduler), a
        missing host or a port that is not 1-65535.
    """
    if text.startswith("local:"):
        k = text.partition(":")[2]
        if not k.isdigit() or int(k) < 1:
            raise InputError(f"--scheduler: local:K needs a worker count K >= 1, got {text!r}")
        check_count(int(k), MAX_LOCAL_WORKERS, "--scheduler local:K workers")
        return "local", int(k)
    scheme, sep, rest = text.partition("://")
    if not sep or not rest:
        raise InputError(f"--scheduler: expected local:K or an address such as "
                         f"tcp://HOST:8786, got {text!r}")
    if scheme not in SCHEDULER_SCHEMES:
        why = {"tls": "TLS needs a security configuration that omnical does not take",
               "inproc": "an in-process address is not reachable from this program",
               "http": "that is the dashboard's address; the scheduler listens on tcp://",
               "https": "that is the dashboard's address; the scheduler listens on tcp://"}
        raise InputError(f"--scheduler {text}: {why.get(scheme, f'unknown scheme {scheme!r}')}"
                         f"; give tcp://HOST:PORT or local:K")
    host, colon, port = rest.rpartition(":")
    if not colon or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise InputError(f"--scheduler {text}: expected tcp://HOST:PORT with a port "
                         "1-65535")
    return "address", text


def probe_scheduler(address: str, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Open (and close) a TCP connection to a ``tcp://HOST:PORT`` scheduler address: a refused
    or unreachable address fails at once instead of after Dask's retries.

    Raises
    ------
    InputError
        Naming the address and why it cannot be reached.
    """
    kind, value = parse_scheduler(address)
    if kind != "address":
        return
    host, _, port = str(value).partition("://")[2].rpartition(":")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        why = (f"no answer within {timeout_s:g} s" if isinstance(exc, TimeoutError)
               else exc.strerror or str(exc))
        raise InputError(f"--scheduler {address}: cannot connect to {host} port {port} "
                         f"({why}); is the scheduler running there?") from None


#: Most local worker processes (``--workers``, ``local:K``).
MAX_LOCAL_WORKERS = 256


def _worker_init() -> None:
    """Initializer of a local worker process: it dies with the program that started it.

    On Linux the kernel kills it when its parent dies (``prctl(PR_SET_PDEATHSIG, SIGKILL)``);
    everywhere a daemon thread polls the parent's process id and ends the worker once the
    parent is gone (``kill -9`` of the parent included). Ctrl-C at a terminal goes to the whole
    process group: the worker ignores it and leaves the interrupt to its parent, which ends
    its workers; SIGTERM ends the worker at once.
    """
    parent = os.getppid()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, int(signal.SIGKILL), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the line above
        os._exit(1)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="omnical-parent-watch", daemon=True).start()


def _stop_workers(pool: ProcessPoolExecutor) -> None:
    """End the pool's worker processes now (an interrupt or error in the parent), without
    waiting for the robots they are computing."""
    procs = list(getattr(pool, "_processes", {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(OSError, AttributeError, ValueError):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(OSError, AttributeError, ValueError, AssertionError):
            proc.join(timeout=5)
            if proc.is_alive():
                proc.kill()


OnRow = Callable[[Task, dict[str, Any]], None]


def execute(tasks: Sequence[Task], seed: int, on_row: OnRow, workers: int = 1,
            scheduler: str | None = None) -> None:
    """Run ``tasks`` and hand each row to ``on_row`` (in this process) as soon as it is done.

    Parameters
    ----------
    tasks : sequence of Task
    seed : int
    on_row : callable
        ``on_row(task, row)``, called in completion order.
    workers : int
        Without ``scheduler``: 1 runs in this process, more a
        :class:`concurrent.futures.ProcessPoolExecutor` of that many processes.
    scheduler : str, optional
        ``local:K``: a Dask ``LocalCluster`` of K single-threaded worker processes on the
        loopback interface, dashboard off; an address (``tcp://HOST:8786``): the Dask cluster
        there (its workers need omnical installed).

    Raises
    ------
    InputError
        For a bad scheduler, a missing ``dask.distributed`` or a cluster that cannot be reached.
    """
    if scheduler is None:
        if workers <= 1:
            for task in tasks:
                on_row(task, run_task(task, seed))
            return
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_worker_init)
        try:
            futures = {pool.submit(run_task, task, seed): task for task in tasks}
            for fut in as_completed(futures):
                on_row(futures[fut], fut.result())
        except BaseException:
            _stop_workers(pool)
            raise
        pool.shutdown(wait=True)
        return
    kind, value = parse_scheduler(scheduler)
    if distributed is None:
        raise InputError("--scheduler needs dask.distributed: pip install 'omnical[dist]'")
    with contextlib.ExitStack() as stack:
        if kind == "local":
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=int(value), threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address=None, silence_logs=logging.ERROR))
            client = stack.enter_context(distributed.Client(cluster))
        else:
            probe_scheduler(str(value))
            try:
                client = stack.enter_context(distributed.Client(
                    str(value), timeout=CONNECT_TIMEOUT_S))
            except (OSError, TimeoutError, ValueError, TypeError) as exc:
                raise InputError(f"--scheduler {value}: cannot reach a Dask scheduler at that "
                                 f"address within {CONNECT_TIMEOUT_S:g} s "
                                 f"({one_line(exc)})") from None
        submitted = {}
        for task in tasks:
            remote = client.submit(run_task, task, seed, pure=False)
            submitted[remote.key] = (remote, task)
        for remote in distributed.as_completed([f for f, _ in submitted.values()]):
            on_row(submitted[remote.key][1], remote.result())
