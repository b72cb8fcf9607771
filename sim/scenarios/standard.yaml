# The standard scenario of omnical validate: OMR IV with true skews within +-3 deg and one
# radius and one arm within +-2 % (the shared model, so both models can be unbiased), a 60 s
# exciting calibration run, 100 Hz encoders, 100 Hz mocap with 0.5 mm / 0.1 deg noise, 1 %
# white wheel slip per 1 kHz step; odometry evaluated on a 20 s held-out exciting run.
# Every field is optional (these are the defaults); add a sweep with e.g.
#   sweep: {parameter: run_length, values: [30, 60, 120]}
name: standard
description: >-
  OMR IV, skews +-3 deg, shared radius and arm +-2 %, 60 s exciting run, mocap 0.5 mm / 0.1 deg,
  1 % white slip; both models, factor graph.
duration_s: 60
trajectory: exciting
held_out_s: 20
held_out_trajectory: exciting
truth_model: shared
skew_max_deg: 3.0
radius_frac: 0.02
arm_frac: 0.02
marker_offset_mm: 0.0
marker_yaw_deg: 0.0
mocap_rate_hz: 100
mocap_noise_mm: 0.5
mocap_noise_deg: 0.1
encoder_rate_hz: 100
slip_sigma: 0.01
slip_burst_rate_hz: 0.0
models: [shared, per-wheel]
estimator: graph
estimate_marker: false
