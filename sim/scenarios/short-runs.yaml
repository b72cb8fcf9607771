# The standard scenario with 20 s calibration runs: the bound grows, coverage should hold.
name: short-runs
description: standard, 20 s calibration runs.
duration_s: 20
