"""Exceptions of omnical: one root, one subclass per area.

Every error that bad input can cause derives from :class:`OmnicalError`; the command line turns
it into a one-line message on stderr and exit code 2. :class:`EstimateUnreliable` is the one
exception that maps to exit code 1: the input was fine, but it cannot determine the answer.
"""

from __future__ import annotations


class OmnicalError(Exception):
    """Root of every omnical exception."""

    exit_code = 2


class InputError(OmnicalError):
    """Bad arguments or values handed to a function (shapes, NaN, ranges)."""


class RobotFileError(OmnicalError):
    """A robot or calibration YAML file that is missing, unreadable or fails validation."""


class LogError(OmnicalError):
    """A log that cannot be read or whose content is not what the format promises."""


class LogFormatError(LogError):
    """A log file that is truncated, corrupt, or of the wrong layout (columns, messages)."""


class MissingTopicError(LogError):
    """A topic (or column, or stream) that the reader needs is absent from the log."""


class TimestampError(LogError):
    """Stamps that are not strictly increasing, duplicated, or not finite."""


class WheelMismatchError(LogError):
    """Wheel names or wheel count of a log that do not match the robot."""


class RobotMismatchError(WheelMismatchError):
    """A robot file that contradicts what the log records of its robot (tick resolution,
    wheel geometry), or wheel speeds no robot drives at."""


class EstimationError(OmnicalError):
    """An estimator that was handed data it cannot work on (no overlap, too few samples)."""


class EstimateUnreliable(OmnicalError):
    """The data cannot determine the parameters (not identifiable, not converged); exit code 1."""

    exit_code = 1
