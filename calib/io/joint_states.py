"""Joint states to wheel angles: the reader of a joints topic, velocities integrated when a
driver publishes no positions, and the tick resolution inferred from the angles."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    pass

from calib.errors import (
    LogFormatError,
    MissingTopicError,
    WheelMismatchError,
)
from calib.io.records import (
    NS_PER_S,
    StreamBuffer,
)
from calib.io.ros_types import stamp_ns
from calib.robot import Robot
from calib.types import Array, IntArray

#: A joint position further than this (in ticks) from a whole tick gets a warning.
TICK_RESIDUAL_WARN = 0.05


class JointReader:
    """Joint states to wheel positions: picks the wheels by name in every message."""

    def __init__(self, src: str, topic: str, robot: Robot | None, capacity: int) -> None:
        self.src, self.topic, self.capacity = src, topic, capacity
        self.wheel_names: tuple[str, ...] = robot.wheel_names if robot is not None else ()
        self.robot = robot
        self.buf: StreamBuffer | None = None
        self._index: dict[tuple[str, ...], list[int]] = {}
        #: Whether the messages carry velocities only (set by the first message).
        self.velocity_only = False

    def _resolve(self, names: tuple[str, ...], k: int) -> list[int]:
        if not self.wheel_names:
            if len(set(names)) != len(names) or not names:
                raise LogFormatError(
                    f"{self.src}: message {k} on {self.topic} names joints {list(names)}; "
                    "expected distinct joint names"
                )
            self.wheel_names = names
        missing = [w for w in self.wheel_names if w not in names]
        if missing:
            if self.robot is not None:
                raise WheelMismatchError(
                    f"{self.src}: wheel names {missing} of the robot {self.robot.name!r} are not "
                    f"in the joint states on {self.topic}, which name {list(names)}"
                )
            raise LogFormatError(
                f"{self.src}: message {k} on {self.topic} lacks joints {missing}; it names "
                f"{list(names)}, the first message {list(self.wheel_names)}"
            )
        return [names.index(w) for w in self.wheel_names]

    def add(self, msg: Any, k: int) -> None:
        names = tuple(msg.name)
        idx = self._index.get(names)
        if idx is None:
            idx = self._index[names] = self._resolve(names, k)
        position = msg.position
        velocity_only = len(position) == 0 and len(msg.velocity) == len(names) > 0
        if self.buf is None:
            self.velocity_only = velocity_only
        elif velocity_only != self.velocity_only:
            had = "velocities only" if self.velocity_only else "positions"
            raise LogFormatError(
                f"{self.src}: message {k} on {self.topic} has {len(position)} positions and "
                f"{len(msg.velocity)} velocities, the messages before it {had}; expected one "
                "kind throughout"
            )
        if velocity_only:
            position = msg.velocity
        elif len(position) != len(names):
            raise LogFormatError(
                f"{self.src}: message {k} on {self.topic} has {len(names)} names but "
                f"{len(position)} positions; expected one position (or, without positions, "
                "one velocity) per joint"
            )
        if self.buf is None:
            self.buf = StreamBuffer(len(self.wheel_names), self.capacity, what="encoder",
                                    source=self.src, where=f"message {{}} on {self.topic}")
        self.buf.append(stamp_ns(msg.header.stamp), [float(position[i]) for i in idx], k)

    def arrays(self) -> tuple[IntArray, Array]:
        """Stamps (ns) and wheel angles (rad): the positions, or the integrated velocities."""
        if self.buf is None or self.buf.n == 0:
            raise MissingTopicError(f"{self.src}: no joint states on {self.topic}")
        t_ns, v = self.buf.arrays()
        if self.velocity_only:
            v = integrate_rates(t_ns, v)
        return t_ns, v


def integrate_rates(t_ns: IntArray, rates: Array) -> Array:
    """Angles from rates at their stamps by the trapezoidal rule, zero at the first stamp.

    Parameters
    ----------
    t_ns : ndarray of int64, shape (N,)
        Stamps in ns, increasing.
    rates : ndarray, shape (N, n)
        Rates in rad/s at those stamps.

    Returns
    -------
    ndarray, shape (N, n)
        Angles in rad.
    """
    out = np.zeros_like(rates, dtype=float)
    if rates.shape[0] > 1:
        dt = np.diff(t_ns).astype(float) / NS_PER_S
        np.cumsum(0.5 * (rates[1:] + rates[:-1]) * dt[:, None], axis=0, out=out[1:])
    return out


def infer_ticks_per_rev(positions: Array, source: str = "<log>",
                        names: Sequence[str] = ()) -> float:
    """The tick resolution implied by quantised wheel angles.

    The positions are whole multiples of a step ``q = 2pi / ticks_per_rev``. The smallest
    non-zero change between samples is ``q`` or a small multiple of it; the largest step that
    every position is a whole multiple of (within 1 % of a tick) is refined by least squares.

    Parameters
    ----------
    positions : ndarray, shape (N, n)
        Wheel angles in rad.
    source : str
        For messages.

    Returns
    -------
    float
        Ticks per revolution, rounded to an integer when within 1e-6 of one.

    Raises
    ------
    LogFormatError
        If the wheels never move or the positions are not quantised.
    """
    x = np.asarray(positions, dtype=float)
    step = _quantisation_step(x)
    if step is None:
        bad = [str(names[j]) if j < len(names) else f"column {j + 1}" for j in range(x.shape[1])
               if _quantisation_step(x[:, j : j + 1]) is None and np.any(x[:, j] != 0)]
        which = f" (not quantised: {bad})" if bad else ""
        raise LogFormatError(
            f"{source}: cannot infer ticks_per_rev: the joint positions are not whole multiples "
            f"of one step{which}; pass a robot (--robot) with ticks_per_rev and wheel names"
        )
    tpr = 2.0 * np.pi / step
    return float(round(tpr)) if abs(tpr - round(tpr)) < 1e-6 * tpr else float(tpr)


def _quantisation_step(x: Array) -> float | None:
    """The largest step every value of ``x`` is a whole multiple of, or None."""
    d = np.abs(np.diff(x, axis=0)).ravel()
    floor = 1e-12 * max(1.0, float(np.abs(x).max(initial=0.0)))
    d = d[d > floor]
    if d.size == 0:
        return None
    q0 = float(d.min())
    flat = x.ravel()
    for m in range(1, 17):
        q = q0 / m
        k = np.rint(flat / q)
        if np.abs(flat / q - k).max() < 0.01:
            kk = float(np.dot(k, k))
            return float(np.dot(k, flat)) / kk if kk > 0 else q
    return None
