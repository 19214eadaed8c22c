# UTIAS MRCLAM robot (iRobot Create, a true differential drive), read by compare.textlog.read_mrclam
# from ../shared/data/mrclam/D6_R1_{Odometry,Groundtruth}.dat. The odometry is the executed
# velocity commands (v, w), turned into wheel speeds through the nominal geometry below; the
# calibration states then absorb the command-vs-real speed error. No IMU and no GNSS: the EKF
# runs on encoders + map_pose (ground truth sub-sampled at 5 Hz plus seeded noise).
name: mrclam
geometry:
  # iRobot Create: 258 mm between the wheels (the Create Open Interface spec computes its
  # Angle sensor from the wheel distances over this 258 mm wheelbase); 72 mm drive wheels.
  # The radius only sets the wheel-speed scale: v, w -> wR, wL -> v, w is exact at nominal.
  track_width_m: 0.258
  wheel_radius_right_m: 0.036
  wheel_radius_left_m: 0.036
  gyro_bias_rad_s: 0.0
process_noise:
  X: 1.0e-5
  Y: 1.0e-5
  psi: 1.0e-6
  wR: 40.0
  wL: 40.0
  RR: 1.0e-10
  RL: 1.0e-10
  b: 1.0e-12
estimator:
  rate_hz: 60.0                 # the paper's rate (odometry ~67 Hz on average)
  calibration: true
  initial_sigma: {X: 1.0, Y: 1.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.003, RL: 0.003, b: 1.0e-6}
sources:
  encoders: {kind: encoders, rate_hz: 67.0, sigma_rad_s: 0.1}
  map_pose: {kind: pose, rate_hz: 5.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.02}
# Plausibility limits of the inputs (fusion.config.InputLimits; every key optional, defaults
# documented there): the log readers drop samples beyond them and count them.
limits:
  max_wheel_speed_rad_s: 14.0   # 0.5 m/s at the nominal radius (the iRobot Create's top speed)
