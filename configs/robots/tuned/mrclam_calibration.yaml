# Produced by: locbench tune ../shared/data/mrclam/D6_R1 --robot configs/robots/mrclam.yaml --window 0:220 --params none --select-calibration 60:10 --calibration-output configs/robots/tuned/mrclam_calibration.yaml --no-offsets --evaluations 300
# Calibration groups chosen on 15 held-out 60 s outages of every absolute
# source (one every 10 s) inside [0, 220) s of mrclam_D6_R1, EKF with every
# subset; median drift ratio to none calibrated (compare.studies.calibration_selection):
#   bias+track         median ratio 0.88 (quartiles 0.78-1.00)
#   track              median ratio 0.88 (quartiles 0.78-1.00)
#   bias               median ratio 1.00 (quartiles 1.00-1.00)
#   radii              median ratio 1.36 (quartiles 1.13-1.77)
#   radii+bias         median ratio 1.36 (quartiles 1.13-1.77)
#   radii+bias+track   median ratio 1.41 (quartiles 1.19-1.74)
#   radii+track        median ratio 1.41 (quartiles 1.19-1.74)
# chose track.
# Include it from the robot config (whose estimator section must not set calibration or calibrate).
estimator:
  calibrate: [track]
