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
estimator:
  rate_hz: 30.0                         # the fastest sensor (IMU, 30 Hz)
  initial_sigma: {X: 10.0, Y: 10.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.01, RL: 0.01, b: 0.01}
# Working frame = local ENU at the first fix (the topic map's datum); no map.
frames:
  T_work_enu: {x_m: 0.0, y_m: 0.0, yaw_rad: 0.0}
# Process noise, sources and their time offsets: tuned/husky.yaml, written by `locbench tune` on
# [0, 220) s, before the scored window (husky_gnss_outage_130s withholds GNSS from 220 s):
#   locbench tune ../shared/data/husky_test1.bag --robot configs/robots/husky.yaml \
#     --topics configs/sources/husky.yaml --window 0:220 \
#     --params encoders.sigma_rad_s,gyro.sigma_rad_s,q_wheel -o configs/robots/tuned/husky.yaml
# (run first on the hand-set values of commit 2be53d2: encoders 0.15 rad/s, gyro 0.02 rad/s, wheel
# noise 10). It found the odometry twist 0.40 s LATE against the IMU (yaw-rate correlation 0.940 ->
# 0.996: diff_drive_controller averages the wheel speeds over a trailing window), so the encoders carry
# time_offset_s -0.396; the GNSS keeps the receiver's covariance (its NIS is reported, 2.4 per dof:
# the SBAS errors are correlated over minutes, which a white model cannot fit). The calibration random
# walks are not tuned by the one-step likelihood (compare.studies.tune.default_parameters says why).
# The calibration groups (estimator.calibrate): tuned/husky_calibration.yaml, chosen by the same command with
# --params none --no-offsets --select-calibration 60:10 --calibration-output configs/robots/tuned/husky_calibration.yaml:
# held-out 60 s outages inside [0, 220) s, the EKF with every subset of the groups, the subset whose
# median drift ratio to none is lowest kept if it gains at least 5 % (its file lists the ratios).
include: [tuned/husky.yaml, tuned/husky_calibration.yaml]
# Plausibility limits of the inputs (fusion.config.LogLimits; every key optional, defaults
# documented there): the log readers drop samples beyond them and count them.
limits:
  max_wheel_speed_rad_s: 12.0   # 2 m/s at the nominal radius (Husky's top speed is 1 m/s), turns in place included
