# A small, fast sweep (30 s crops): 2 seeds x 2 estimators x calibration on/off x 2 outage lengths = 16 runs.
# Also shows the other parameter kinds (an estimator option axis, a robot-config value).
name: quick
duration_s: 30
seeds: [0, 1]
logs: [sim]
scenarios: [e3_total_outage]
estimators: [ekf, dead-reckoning]
calibration: [true, false]
parameters:
  outage_start_s: [10]
  outage_duration_s: [8, 16]
