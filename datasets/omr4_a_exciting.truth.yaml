format: omnical-calibration/1
name: omr4-truth
ticks_per_rev: 28000
wheels:
- {name: wheel_1, beta_deg: 0.0, encoder_sign: 1, radius_m: 0.03971232381855958, arm_m: 0.19720799637545947,
  skew_deg: 1.1942072846210143}
- {name: wheel_2, beta_deg: 120.0, encoder_sign: 1, radius_m: 0.03935497779674263, arm_m: 0.20275484973786106,
  skew_deg: -1.953986871761425}
- {name: wheel_3, beta_deg: 240.0, encoder_sign: 1, radius_m: 0.04050012526192664, arm_m: 0.1997761098501246,
  skew_deg: 0.8707111931837668}
topics: {joints: /joint_states, pose: /mocap/pose, imu: /imu}
model: per-wheel
mocap_extrinsic: {x_m: 0.0, y_m: 0.0, yaw_deg: 0.0, estimated: false}
fit: {source: simulated truth, nominal: omr4, skew_max_deg: 3.0, radius_frac: 0.02, arm_frac: 0.02, mocap_offset_max_m: 0.0,
  mocap_yaw_max_deg: 0.0}
