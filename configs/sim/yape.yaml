# Simulator of a Yape-like robot (`locbench simulate`, `open_log("sim:SEED")`).
# Loaded strictly: unknown keys, wrong types and impossible values are errors.
# Nominal geometry and the GNSS lever arm come from configs/robots/yape.yaml;
# this file holds what the real robot "is" (true radii, gyro bias), the sensor
# noise, the clock and the frames of the simulated site. Sensor rates must
# divide truth.integration_rate_hz.
clock:
  epoch_unix_s: 1700000000.0        # header stamp of the main run's first truth sample
  mapping_offset_s: -1800.0          # the mapping run was recorded this long before
  jitter_sigma_s: 0.0015             # header-stamp jitter, clipped to +-2.5 sigma (and +-0.4 period)
  latency_s: 0.004                   # bag record time = header stamp + latency + |N(0, latency_jitter_s)|
  latency_jitter_s: 0.001
truth:
  integration_rate_hz: 1000.0        # exact arc integration of the commanded twist
  output_rate_hz: 200.0              # ground truth and calibration truth rate
  wheel_radius_right_error: 0.0075   # true RR = nominal * (1 + error)
  wheel_radius_left_error: -0.005    # true RL = nominal * (1 + error)
  gyro_bias_rad_s: -0.001            # initial true gyro yaw-rate bias; negative on purpose: the
                                     # nominal radii make encoder odometry turn right (-0.014 rad/s at
                                     # 0.55 m/s), and a positive bias would cancel that error in a
                                     # fusion without calibration instead of adding to it
  gyro_bias_walk_rad_s_sqrt_s: 5.0e-6
  max_accel_m_s2: 0.5                # commanded-twist rate limits
  max_yaw_accel_rad_s2: 1.0
encoders:
  rate_hz: 100.0
  counts_per_rev: 4096.0
  sigma_rad_s: 0.01                  # white noise on top of the count quantisation
gyro:
  rate_hz: 100.0
  sigma_rad_s: 0.005
gnss:
  rate_hz: 10.0
  sigma_m: 0.02                      # RTK horizontal noise per axis
  sigma_up_m: 0.04
  antenna_height_m: 0.8
  degraded_duration_s: 40.0          # last seconds of the main run: covered area
  degraded_ramp_s: 5.0
  degraded_sigma_m: 0.7              # white part, per axis
  degraded_bias_sigma_m: 0.6         # Gauss-Markov (multipath) part, per axis
  degraded_bias_tau_s: 8.0
  no_fix_count: 5.0                  # fixes with STATUS_NO_FIX inside the degraded zone
map_pose:
  rate_hz: 20.0
  sigma_xy_m: 0.05
  sigma_yaw_rad: 0.01
frames:
  # map <- ENU: p_map = R(yaw) p_enu + [x, y]. configs/robots/yape.yaml
  # frames.T_work_enu must hold the same numbers (a test checks it).
  T_map_enu: {x_m: -42.0, y_m: 17.5, yaw_rad: 0.6108652381980153}   # 35 deg
  # the ENU origin of the simulated site (configs/sources/yape.yaml gnss.datum matches it)
  datum: {lat_deg: 45.4781, lon_deg: 9.2273, alt_m: 122.0}
