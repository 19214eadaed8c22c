# The robot of the TUC SLAM dataset's Lecture Hall run (indoor, 1384 s, ~733 m), read through
# the column map configs/sources/tuc_lecture_hall.yaml. The dataset does not state the robot.
# Nominal geometry ASSUMED: an indoor differential-drive base of Pioneer 3-DX size (195 mm
# wheels, 0.33 m track), chosen only because it is a common research platform of that size and
# the speeds fit it (up to 0.92 m/s, 2.6 rad/s). The odometry is a body twist (v, w), turned into
# wheel speeds wR, wL = (v +- w T / 2) / R, so the radii and track only set the wheel-speed scale:
# v, w -> wR, wL -> v, w is exact at nominal. What calibration estimates is relative: RR/R and
# RL/R scale the speed and, through their difference over T, the yaw rate (the odometry is 2.6 %
# long in distance and ~7 % over-rotated: see ../shared/data/README.md). No IMU, no GNSS: the EKF
# runs on encoders + map_pose (the ground truth sub-sampled at 1 Hz plus seeded noise).
name: tuc
geometry:
  track_width_m: 0.33
  wheel_radius_right_m: 0.0975
  wheel_radius_left_m: 0.0975
  gyro_bias_rad_s: 0.0
estimator:
  rate_hz: 20.0                 # odometry at 10 Hz: two ticks per sample (60 Hz would only add empty ticks)
  initial_sigma: {X: 1.0, Y: 1.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.003, RL: 0.003, b: 1.0e-6}
# Process noise and sources with their time offset: tuned/tuc.yaml, written by `locbench tune` on
# [0, 220) s, before the scored window (mrclam_pose_outage_130s withholds the map pose from 220 s):
#   locbench tune ../shared/data/tuc_slam/Lecture_Hall --robot configs/robots/tuc.yaml \
#     --topics configs/sources/tuc_lecture_hall.yaml --window 0:220 \
#     --params encoders.sigma_rad_s,q_wheel -o configs/robots/tuned/tuc.yaml
# (run first on first guesses scaled from mrclam.yaml: process_noise X, Y 1e-5, psi 1e-6, wR, wL 10,
# RR, RL 1e-10, b 1e-12; encoders sigma 0.5 rad/s at 10 Hz; map_pose 0.05 m, 0.02 rad at 1 Hz). It
# found the odometry twist 0.52 s AHEAD of the ground truth (yaw-rate correlation 0.744 -> 0.812), so the
# encoders carry time_offset_s +0.516, and a real yaw rate 0.87 x the odometry's (the over-rotation,
# absorbed by the radii, or by the track: calibrating both leaves them poorly separable). The map pose
# keeps its configured sigmas (its noise is seeded from the reference); the calibration random walks
# are not tuned by the one-step likelihood (compare.studies.tune.default_parameters says why).
# The calibration groups (estimator.calibrate): tuned/tuc_calibration.yaml, chosen by the same command with
# --params none --no-offsets --select-calibration 60:10 --calibration-output configs/robots/tuned/tuc_calibration.yaml:
# held-out 60 s outages inside [0, 220) s, the EKF with every subset of the groups, the subset whose
# median drift ratio to none is lowest kept if it gains at least 5 % (its file lists the ratios).
include: [tuned/tuc.yaml, tuned/tuc_calibration.yaml]
