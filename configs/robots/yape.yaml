# Yape-like two-wheeled robot (paper Section III) as simulated by `locbench simulate`.
# Units are in the key names. Process noise: continuous white-noise spectral
# densities (unit^2 / s) of each state's random walk; Q(Ts) = diag(q) * Ts.
name: yape
geometry:
  track_width_m: 0.50
  wheel_radius_right_m: 0.125
  wheel_radius_left_m: 0.125
  gyro_bias_rad_s: 0.0
process_noise:
  X: 7.0e-6
  Y: 7.0e-6
  psi: 1.0e-6
  wR: 4.0
  wL: 4.0
  RR: 1.0e-10
  RL: 1.0e-10
  b: 1.0e-9
estimator:
  rate_hz: 60.0
  calibration: true
  initial_sigma: {X: 10.0, Y: 10.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.005, RL: 0.005, b: 0.01}
sources:
  encoders: {kind: encoders, rate_hz: 100.0, sigma_rad_s: 0.065}
  gyro: {kind: gyro, rate_hz: 100.0, sigma_rad_s: 0.005}
  gnss: {kind: gnss, rate_hz: 10.0, sigma_m: 0.02, lever_arm_d_m: 0.30, lever_arm_alpha_rad: 0.0}
  map_pose: {kind: pose, rate_hz: 20.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.01}
# GNSS ENU -> working (map) frame: p_map = R(yaw) p_enu + [x, y]. These are the
# simulator's true map <- ENU transform (configs/sim/yape.yaml frames.T_map_enu:
# the map is rotated 35 deg and shifted); `locbench align` recovers it from the
# simulated mapping run. A test checks the two files agree.
frames:
  T_work_enu: {x_m: -42.0, y_m: 17.5, yaw_rad: 0.6108652381980153}
# Plausibility limits of the inputs (fusion.config.LogLimits; every key optional, defaults
# documented there): the log readers drop samples beyond them and count them.
limits:
  max_wheel_speed_rad_s: 12.0   # 1.5 m/s at the nominal radius (the robot drives at about 0.55 m/s)
