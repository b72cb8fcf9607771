# Robots whose wheels err the way the real OptiOdom omni robot's do (the five shared
# sessions calibrated without flags: an additive wheel-angle random walk of 0.05 rad/sqrt(s)
# beside a relative slip, each wheel read 2-4 ms off its stamp, motion capture of a few
# tenths of a mm and 0.2 deg, 25 Hz encoders and mocap). The slip is at the largest level
# the 1 kHz simulator draws without clipping (30 % per 1 ms step, 0.95 % of a wheel's
# rotation over 1 s); the real sessions show up to 2 % per second. The noise levels are
# estimated from each robot's residuals, as calibrate does without noise flags, and
# recorded per robot.
name: real-like
description: >-
  OMR IV with real-like wheels: wheel walk 0.05 rad/sqrt(s) plus 30 % slip per 1 ms step,
  wheels read 2.5 ms off their stamps, mocap 0.3 mm / 0.2 deg, 25 Hz; noise levels estimated
  per robot.
duration_s: 60
trajectory: exciting
held_out_s: 20
held_out_trajectory: exciting
truth_model: shared
skew_max_deg: 3.0
radius_frac: 0.02
arm_frac: 0.02
mocap_rate_hz: 25
mocap_noise_mm: 0.3
mocap_noise_deg: 0.2
encoder_rate_hz: 25
slip_sigma: 0.3
wheel_walk: 0.05
encoder_jitter_ms: 2.5
models: [shared]
estimator: graph
estimate_noise: true
