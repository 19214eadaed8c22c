# Produced by: locbench tune ../shared/data/tuc_slam/Lecture_Hall --robot configs/robots/tuc.yaml --topics configs/sources/tuc_lecture_hall.yaml --window 0:220 --params encoders.sigma_rad_s,q_wheel --evaluations 300 -o configs/robots/tuned/tuc.yaml
# Tuned on [0, 220) s of Lecture_Hall: time offsets by yaw-rate cross-correlation,
# noise by maximum likelihood of the EKF innovations (45 evaluations).
# Include it from a robot config that holds name, geometry and estimator: include: <this file>
process_noise: {X: 1.0e-05, Y: 1.0e-05, psi: 1.0e-06, wR: 0.13454942184023866, wL: 0.13454942184023866,
  RR: 1.0e-10, RL: 1.0e-10, b: 1.0e-12, T: 1.0e-08}
sources:
  encoders: {kind: encoders, rate_hz: 10.0, time_offset_s: 0.5159311234143589, sigma_rad_s: 0.150240350432929}
  map_pose: {kind: pose, rate_hz: 1.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.02}
