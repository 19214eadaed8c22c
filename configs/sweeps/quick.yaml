# A small, fast sweep (30 s crops): 2 seeds x 2 outage lengths x (the EKF with calibration on and off, dead
# reckoning once: it cannot calibrate) = 12 cells (`locbench sweep configs/sweeps/quick.yaml --list`).
# Other parameter kinds, an estimator option (smoother.lag_s) and a robot-config value by its dotted path
# (robot.process_noise.b), are shown in compare/studies/sweep.py.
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
