# Produced by: locbench tune ../shared/data/husky_test1.bag --robot configs/robots/husky.yaml --topics configs/sources/husky.yaml --window 0:220 --params encoders.sigma_rad_s,gyro.sigma_rad_s,q_wheel --evaluations 300 -o configs/robots/tuned/husky.yaml
# Tuned on [0, 220) s of husky_test1: time offsets by yaw-rate cross-correlation,
# noise by maximum likelihood of the EKF innovations (120 evaluations).
# Include it from a robot config that holds name, geometry and estimator: include: <this file>
process_noise: {X: 0.0001, Y: 0.0001, psi: 1.0e-05, wR: 0.054785891808976514, wL: 0.054785891808976514,
  RR: 1.0e-08, RL: 1.0e-08, b: 1.0e-08, T: 1.0e-08}
sources:
  encoders: {kind: encoders, rate_hz: 10.0, time_offset_s: -0.3958805368930666, sigma_rad_s: 0.08694313525532708}
  gyro: {kind: gyro, rate_hz: 30.0, sigma_rad_s: 0.002086079375362526}
  gnss: {kind: gnss, rate_hz: 2.5, lever_arm_d_m: 0.0, lever_arm_alpha_rad: 0.0, sigma_m: 1.0}
