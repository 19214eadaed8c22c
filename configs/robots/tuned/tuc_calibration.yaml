# Produced by: locbench tune ../shared/data/tuc_slam/Lecture_Hall --robot configs/robots/tuc.yaml --topics configs/sources/tuc_lecture_hall.yaml --window 0:220 --params none --select-calibration 60:10 --calibration-output configs/robots/tuned/tuc_calibration.yaml --no-offsets --evaluations 300
# Calibration groups chosen on 15 held-out 60 s outages of every absolute
# source (one every 10 s) inside [0, 220) s of Lecture_Hall, EKF with every
# subset; median drift ratio to none calibrated (compare.studies.calibration_selection):
#   radii              median ratio 0.95 (quartiles 0.43-1.04)
#   radii+bias         median ratio 0.95 (quartiles 0.43-1.04)
#   bias               median ratio 1.00 (quartiles 1.00-1.00)
#   bias+track         median ratio 1.09 (quartiles 0.96-4.19)
#   track              median ratio 1.09 (quartiles 0.96-4.19)
#   radii+bias+track   median ratio 2.68 (quartiles 1.87-5.39)
#   radii+track        median ratio 2.68 (quartiles 1.87-5.39)
# chose radii.
# Include it from the robot config (whose estimator section must not set calibration or calibrate).
estimator:
  calibrate: [radii]
