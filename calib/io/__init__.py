"""Log readers and writers (CONVENTIONS section 3): MCAP / rosbag2, CSV + TUM, OptiOdom.

Every reader returns :class:`calib.runlog.RunLog` values and every writer takes them. This
package's ``__init__`` only re-exports; the code lives in one module per concern:

:mod:`calib.io.api`
    The entry points :func:`read_logs` / :func:`read_log` (detect the format, read, fit to a
    robot) and :func:`write_log` / :func:`write_odometry`.
:mod:`calib.io.detect`
    :func:`detect_format` and :data:`FORMATS`.
:mod:`calib.io.mcap_io`, :mod:`calib.io.csv_io`, :mod:`calib.io.optiodom`
    One module per format: its reader, its writer and its constants (magic bytes, file names).
:mod:`calib.io.records`
    What the formats share: :class:`~calib.io.records.StreamBuffer`, the time origin and ns/s
    conversions, the ``omnical`` run record (:data:`DERIVED_META`), fitting a run to a robot.
:mod:`calib.io.text`, :mod:`calib.io.counters`
    Line and number parsing for the text formats; unwrapping tick counters that wrap.

Quaternion/yaw conversion is in :mod:`calib.se2`, the odometry track written on ``/odom`` in
:mod:`calib.odometry`. The format modules import the shared modules, never this package.

Choices every reader and writer shares
--------------------------------------
Time
    Stamps are parsed to integer nanoseconds first. If the earliest stamp of a log is at least
    ``EPOCH_THRESHOLD_NS`` (1e6 s, i.e. a wall-clock epoch), the whole second at or below it is
    subtracted from every stream and kept as ``meta["time_origin_ns"]``, so that float64 seconds
    keep nanosecond resolution; the writers add it back. Logs stamped from zero (simulator,
    OptiOdom) keep their times unchanged.
Heading
    Ground-truth yaw is continuous (``numpy.unwrap`` of the quaternion's yaw); its first sample
    lies in (-pi, pi] unless the source itself stores a continuous heading (OptiOdom).
Streaming
    Readers go message by message (line by line) into preallocated or chunk-grown numpy arrays;
    they never keep lists of message objects.
Meta
    ``RunLog.meta`` always has ``format`` (``mcap``, ``rosbag2``, ``csv``, ``optiodom``),
    ``ticks_per_rev_source`` and ``warnings`` (a list of strings); MCAP logs add ``topics``
    (``[{"topic", "type", "count"}]``). Everything else in ``meta`` is persisted by the writers
    (an ``omnical`` metadata record in MCAP, ``omnical.json`` beside CSV files) and read back.
Wheel names and a robot
    With a robot, MCAP joint states are looked up by the robot's wheel names; named CSV columns
    are reordered with :meth:`RunLog.select_wheels`; positional columns (OptiOdom ``ticks1..3``,
    CSV headers like ``ticks1``) are mapped by position after checking the count.
Plausibility and gaps
    :func:`read_logs` refuses unit mistakes (:mod:`calib.plausibility`: times in milliseconds,
    and with a robot ground-truth positions in millimetres or centimetres, headings in degrees,
    joint angles in degrees, tick columns holding angles), then splits a run where its ground
    truth or its encoders drop out into parts ``NAME#1``, ``NAME#2``..., announcing each split
    as a :class:`calib.plausibility.DataWarning`. ``check=False`` and ``split_gaps=False`` read
    the data as it is (``omnical info``; ``omnical convert`` keeps runs whole).
"""

from calib.io.api import read_log, read_logs, write_log, write_odometry
from calib.io.csv_io import read_tum, write_tum
from calib.io.detect import FORMATS, detect_format
from calib.io.optiodom import read_optiodom_robot
from calib.io.records import DERIVED_META, EPOCH_THRESHOLD_NS

__all__ = [
    "DERIVED_META",
    "EPOCH_THRESHOLD_NS",
    "FORMATS",
    "detect_format",
    "read_log",
    "read_logs",
    "read_optiodom_robot",
    "read_tum",
    "write_log",
    "write_odometry",
    "write_tum",
]
