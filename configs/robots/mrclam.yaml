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
estimator:
  rate_hz: 60.0                 # the paper's rate (odometry ~67 Hz on average)
  initial_sigma: {X: 1.0, Y: 1.0, psi: 3.14, wR: 1.0, wL: 1.0, RR: 0.003, RL: 0.003, b: 1.0e-6}
# Process noise and sources with their time offset: tuned/mrclam.yaml, written by `locbench tune` on
# [0, 220) s of D6_R1, before the scored window (mrclam_pose_outage_130s withholds the pose from 220 s):
#   locbench tune ../shared/data/mrclam/D6_R1 --robot configs/robots/mrclam.yaml --window 0:220 \
#     --params encoders.sigma_rad_s,q_wheel -o configs/robots/tuned/mrclam.yaml
# (run first on the hand-set values of commit 2be53d2: encoders 0.1 rad/s, wheel noise 40). It found the
# velocity commands 0.21 s AHEAD of the motion capture (yaw-rate correlation 0.854 -> 0.906), so the
# encoders carry time_offset_s +0.212, and a real yaw rate 0.88 x the commanded one (reported, absorbed
# by the radii, or the track when calibrated). The map pose keeps the reader's covariance (its noise is
# seeded by compare.textlog.read_mrclam, not set here); the calibration random walks are not tuned by the
# one-step likelihood (compare.studies.tune.default_parameters says why).
# The calibration groups (estimator.calibrate): tuned/mrclam_calibration.yaml, chosen by the same command with
# --params none --no-offsets --select-calibration 60:10 --calibration-output configs/robots/tuned/mrclam_calibration.yaml:
# held-out 60 s outages inside [0, 220) s, the EKF with every subset of the groups, the subset whose
# median drift ratio to none is lowest kept if it gains at least 5 % (its file lists the ratios).
include: [tuned/mrclam.yaml, tuned/mrclam_calibration.yaml]
# Plausibility limits of the inputs (fusion.config.LogLimits; every key optional, defaults
# documented there): the log readers drop samples beyond them and count them.
limits:
  max_wheel_speed_rad_s: 14.0   # 0.5 m/s at the nominal radius (the iRobot Create's top speed)
