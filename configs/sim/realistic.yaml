# The realistic preset (`locbench simulate --preset realistic`,
# `simulated_log(seed, preset="realistic")`): the Yape world of yape.yaml, which
# it includes unchanged, plus the ways a real robot departs from the
# estimators' model (issue 13). Each effect is one key and is off at 0, so a
# copy of this file with all but one set to 0 switches that one on alone.
# The truth stays the simulator's own exact integration of the body motion.
include: yape.yaml
realism:
  # Longitudinal slip growing with acceleration: rim speed = ground speed *
  # (1 + k a). At the route's 0.5 m/s^2 limit, 2 % (tyres on pavement at low
  # speed slip a few per cent under traction).
  longitudinal_slip_per_accel_s2_m: 0.04
  # Skid-steer lateral slip in turns: the wheels turn the body as if the track
  # were T (1 + 0.03 + 0.15 |yaw rate| s/rad): 1.03 T creeping, ~1.10 T in the
  # route's 0.5 rad/s turns. A two-wheeled robot with casters scrubs far less
  # than a four-wheel skid-steer (the Husky: 1.8-2 T).
  track_excess: 0.03
  track_excess_per_rad_s: 0.15
  # ... and the body slides sideways in turns (instantaneous centre of rotation
  # 3 cm ahead of the axle): lateral velocity = -0.03 m * yaw rate.
  icr_offset_m: 0.03
  # Tyre radius varying slowly with load and pressure: 0.3 % (0.4 mm) standard
  # deviation per wheel, correlated over 5 minutes (Gauss-Markov).
  radius_variation_sigma: 0.003
  radius_variation_tau_s: 300.0
  # Gyro scale-factor error of a MEMS IMU: 1 %.
  gyro_scale_factor_error: 0.01
  # SBAS-like GNSS errors correlated in time: Gauss-Markov, 0.7 m per axis
  # (~1 m horizontal), correlation time 60 s (issue 13: ~1 m, 30-120 s). The
  # receiver's reported covariance includes it (sigma ~0.7 m per axis).
  gnss_correlated_sigma_m: 0.7
  gnss_correlated_tau_s: 60.0
  # The receiver stamps its solution 50 ms after the epoch it describes.
  gnss_solution_latency_s: 0.05
# Transport latency (issue 12): the fixes reach the robot 150 ms after their
# stamps plus up to 50 ms of jitter; the stamps stay true. Every other source
# is on time. (Per sensor: encoders, gyro, gnss, map_pose; default 0.)
transport:
  gnss: {delay_s: 0.15, jitter_s: 0.05}
