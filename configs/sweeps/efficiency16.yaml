# 16 EKF runs (16 seeds, the full main run) for the parallel-efficiency check:
#   time locbench sweep configs/sweeps/efficiency16.yaml -o /tmp/eff1 --workers 1
#   time locbench sweep configs/sweeps/efficiency16.yaml -o /tmp/eff2 --workers 2
name: efficiency16
seeds: {from: 0, count: 16}
logs: [sim]
scenarios: [e3_total_outage]
estimators: [ekf]
calibration: [true]
