# Produced by: locbench tune ../shared/data/mrclam/D6_R1 --robot configs/robots/mrclam.yaml --window 0:220 --params encoders.sigma_rad_s,q_wheel --evaluations 300 -o configs/robots/tuned/mrclam.yaml
# Tuned on [0, 220) s of mrclam_D6_R1: time offsets by yaw-rate cross-correlation,
# noise by maximum likelihood of the EKF innovations (40 evaluations).
# Include it from a robot config that holds name, geometry and estimator: include: <this file>
process_noise: {X: 1.0e-05, Y: 1.0e-05, psi: 1.0e-06, wR: 2.0565268621920048, wL: 2.0565268621920048,
  RR: 1.0e-10, RL: 1.0e-10, b: 1.0e-12, T: 1.0e-08}
sources:
  encoders: {kind: encoders, rate_hz: 67.0, time_offset_s: 0.21197097327076653, sigma_rad_s: 0.15697941979291943}
  map_pose: {kind: pose, rate_hz: 5.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.02}
