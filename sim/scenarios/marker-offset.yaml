# The standard scenario with the mocap marker up to 20 mm off the base frame in x and y; the
# offset is estimated with the parameters (its yaw is a gauge with the mean skew and stays 0).
name: marker-offset
description: standard, mocap marker offset within +-20 mm, estimated with the parameters.
marker_offset_mm: 20.0
estimate_marker: true
