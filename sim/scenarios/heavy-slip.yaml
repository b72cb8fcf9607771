# The standard scenario on a slippery floor: 3 % white slip and slip bursts (0.1 per s, 30 %
# for 0.3 s) that the estimators' noise model does not contain (the robust loss handles them).
name: heavy-slip
description: standard, 3 % white slip plus slip bursts (0.1 /s, 30 %) outside the noise model.
slip_sigma: 0.03
slip_burst_rate_hz: 0.1
burst_slip_sigma: 0.3
