# Produced by: locbench tune ../shared/data/husky_test1.bag --robot configs/robots/husky.yaml --topics configs/sources/husky.yaml --window 0:220 --params none --select-calibration 60:10 --calibration-output configs/robots/tuned/husky_calibration.yaml --no-offsets --evaluations 300
# Calibration groups chosen on 16 held-out 60 s outages of every absolute
# source (one every 10 s) inside [0, 220) s of husky_test1, EKF with every
# subset; median drift ratio to none calibrated (compare.studies.calibration_selection):
#   radii              median ratio 1.00 (quartiles 0.71-1.06)
#   track              median ratio 1.00 (quartiles 0.98-1.00)
#   radii+track        median ratio 1.01 (quartiles 0.77-1.04)
#   radii+bias+track   median ratio 1.69 (quartiles 1.18-2.60)
#   radii+bias         median ratio 1.73 (quartiles 1.17-2.60)
#   bias               median ratio 2.06 (quartiles 1.23-3.08)
#   bias+track         median ratio 2.14 (quartiles 1.20-3.03)
# chose none: no subset beats calibration off by 5 % on these windows.
# Include it from the robot config (whose estimator section must not set calibration or calibrate).
estimator:
  calibrate: []
