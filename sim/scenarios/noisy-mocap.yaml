# The standard scenario with a poor motion-capture system: 3 mm / 0.5 deg white noise.
name: noisy-mocap
description: standard, mocap noise 3 mm / 0.5 deg (the estimators are told so).
mocap_noise_mm: 3.0
mocap_noise_deg: 0.5
