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
# Noise values are first guesses scaled from configs/robots/mrclam.yaml; the calibration owner
# tunes them (issue 13) on data before any scored window.
name: tuc
geometry:
  track_width_m: 0.33
  wheel_radius_right_m: 0.0975
  wheel_radius_left_m: 0.0975
  gyro_bias_rad_s: 0.0
process_noise:
  X: 1.0e-5
  Y: 1.0e-5
  psi: 1.0e-6
  wR: 10.0                      # mrclam's 40 scaled by its (0.036 / 0.0975)^2, rounded up
  wL: 10.0
  RR: 1.0e-10
  RL: 1.0e-10
  b: 1.0e-12
estimator:
  rate_hz: 20.0                 # odometry at 10 Hz: two ticks per sample (60 Hz would only add empty ticks)
  calibration: true
  initial_sigma: {X: 1.0, Y: 1.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.003, RL: 0.003, b: 1.0e-6}
sources:
  # sigma of the twist's v (0.05 m/s, the file's var_vx 0.0025) over the nominal radius
  encoders: {kind: encoders, rate_hz: 10.0, sigma_rad_s: 0.5}
  map_pose: {kind: pose, rate_hz: 1.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.02}
