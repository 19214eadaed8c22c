# Drift at the end of a total outage of the absolute sources against the outage
# length, EKF and smoother, calibration on and off, spread over 4 simulator seeds.
# locbench sweep configs/sweeps/outage_drift.yaml --workers 2
name: outage_drift
description: E3-style total outage from t=220 s, length varied; drift at the window's end.
seeds: [0, 1, 2, 3]
logs: [sim]
scenarios: [e3_total_outage]
estimators:
  - ekf
  - {name: smoother, options: {lag_s: 2.0}}
calibration: [true, false]
parameters:
  outage_duration_s: [30, 60, 130]
