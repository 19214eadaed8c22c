# Clearpath Husky A200 of robot_localization's test1.bag (../shared/data/husky_test1.bag):
# a 4-wheel skid-steer robot treated as a differential drive, wheel odometry as a
# nav_msgs/Odometry twist, a Microstrain 3DM-GX2 IMU (yaw rate only) and a ~1 m SBAS fix.
# Topic map: configs/sources/husky.yaml.
name: husky
geometry:
  # EFFECTIVE track [m], not the physical 0.555 m: a skid-steer robot turns as if its
  # wheels were much further apart. The odometry twist was computed by
  # husky_velocity_controller with wheel_separation 0.555 m x wheel_separation_multiplier
  # 1.875 = 1.0406 m, and configs/sources/husky.yaml turns it back into wheel speeds with
  # that same 1.0406 m (so wR, wL are the controller's wheel speeds). The model's track is
  # then 1.0406 m / k, where k = (IMU yaw rate) / (odometry-twist yaw rate) fitted offline
  # on the whole bag (tests/test_real_logs.py::test_husky_effective_track_fit recomputes it):
  #   heading change over 10 s windows that turn > 0.3 rad, LSQ with a bias term: k = 1.057
  #   total heading change over the bag:                                         k = 1.040
  #   1 s moving averages, IMU regressed on odometry:                            k = 1.013
  # k = 1.04 -> track_width_m = 1.0406 / 1.04 = 1.00 m.
  track_width_m: 1.00
  wheel_radius_right_m: 0.1651          # Husky 13" tyres (husky_description)
  wheel_radius_left_m: 0.1651
  gyro_bias_rad_s: 0.0
process_noise:
  X: 1.0e-4
  Y: 1.0e-4
  psi: 1.0e-5
  wR: 10.0
  wL: 10.0
  RR: 1.0e-8
  RL: 1.0e-8
  b: 1.0e-8
estimator:
  rate_hz: 30.0                         # the fastest sensor (IMU, 30 Hz)
  calibration: true
  initial_sigma: {X: 10.0, Y: 10.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.01, RL: 0.01, b: 0.01}
sources:
  encoders: {kind: encoders, rate_hz: 10.0, sigma_rad_s: 0.15}
  gyro: {kind: gyro, rate_hz: 30.0, sigma_rad_s: 0.02}        # the IMU reports 4e-4 (rad/s)^2
  gnss: {kind: gnss, rate_hz: 2.5, sigma_m: 1.0, lever_arm_d_m: 0.0, lever_arm_alpha_rad: 0.0}
# Working frame = local ENU at the first fix (the topic map's datum); no map.
frames:
  T_work_enu: {x_m: 0.0, y_m: 0.0, yaw_rad: 0.0}
# Plausibility limits of the inputs (fusion.config.InputLimits; every key optional, defaults
# documented there): the log readers drop samples beyond them and count them.
limits:
  max_wheel_speed_rad_s: 12.0   # 2 m/s at the nominal radius (Husky's top speed is 1 m/s), turns in place included
