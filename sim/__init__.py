"""omnical.sim: a simulator of three-wheeled omni robots for testing the calibration.

``sim`` imports ``calib``, never the reverse. The one-call entry point is
:func:`sim.sensors.simulate_run` (re-exported here)::

    import numpy as np
    from calib.robot import Robot
    from sim import draw_truth, exciting, simulate_run
    rng = np.random.default_rng(1)
    nominal = Robot.nominal_omr4()
    truth = draw_truth(nominal, rng)                 # a Calibration with per-wheel values
    res = simulate_run(nominal, truth, exciting(rng, 60.0), 60.0, rng)
    res.log                                          # a calib.runlog.RunLog

Modules
-------
Motion and sensors:

- :mod:`sim.trajectories`: commanded motions (the seed's waypoint form, calibration motions);
- :mod:`sim.kinematic`: the kinematic mode (the true robot on SE(2), wheel slip, roller ripple);
- :mod:`sim.dynamic`: the dynamic mode (motors, gearheads, wheels and platform, seed section 3),
  with the drive-train presets of :mod:`sim.motor`;
- :mod:`sim.statespace`: the platform's state-space model (seed section 4.1);
- :mod:`sim.sensors`: encoders, mocap and gyro on the motion, and :func:`simulate_run`;
- :mod:`sim.truth`: drawing a true robot around a nominal one.

Studies:

- :mod:`sim.validation`: the standard scenario and the estimation-error study over seeds;
- :mod:`sim.power`: the drives' power study (seed Fig. 6), presented by :mod:`sim.power_report`
  (summary, ``power_grid.csv``, ``power.png``).

Command line (:mod:`sim.cli`, plugged into ``omnical`` through the ``omnical.commands`` entry
points): :mod:`sim.cli.simulate` (``omnical simulate``) and :mod:`sim.cli.power`
(``omnical power``).
"""

from typing import TYPE_CHECKING

from calib._lazy import lazy_exports

if TYPE_CHECKING:
    from sim.kinematic import Motion, SlipSettings, simulate_kinematic
    from sim.sensors import (
        EncoderSettings,
        GyroSettings,
        MocapSettings,
        SensorSettings,
        SimResult,
        simulate_run,
        unwrap_counter,
        wrap_counter,
    )
    from sim.trajectories import (
        TRAJECTORY_NAMES,
        Trajectory,
        circle,
        exciting,
        line,
        make_trajectory,
        rotation,
        square,
        still,
        waypoints,
    )
    from sim.truth import draw_truth

__all__ = [
    "TRAJECTORY_NAMES",
    "EncoderSettings",
    "GyroSettings",
    "MocapSettings",
    "Motion",
    "SensorSettings",
    "SimResult",
    "SlipSettings",
    "Trajectory",
    "circle",
    "draw_truth",
    "exciting",
    "line",
    "make_trajectory",
    "rotation",
    "simulate_kinematic",
    "simulate_run",
    "square",
    "still",
    "unwrap_counter",
    "waypoints",
    "wrap_counter",
]

#: Where each public name lives. The names are imported on first use (PEP 562): a plug-in that
#: imports one ``sim`` module (``omnical``'s parser imports ``sim.cli.*``) does not load the
#: sensor models, and with them ``calib.io``.
_HOME = {
    **dict.fromkeys(("Motion", "SlipSettings", "simulate_kinematic"), "kinematic"),
    **dict.fromkeys(("EncoderSettings", "GyroSettings", "MocapSettings", "SensorSettings",
                     "SimResult", "simulate_run", "unwrap_counter", "wrap_counter"), "sensors"),
    **dict.fromkeys(("TRAJECTORY_NAMES", "Trajectory", "circle", "exciting", "line",
                     "make_trajectory", "rotation", "square", "still", "waypoints"),
                    "trajectories"),
    "draw_truth": "truth",
}


__getattr__, __dir__ = lazy_exports(__name__, _HOME)
