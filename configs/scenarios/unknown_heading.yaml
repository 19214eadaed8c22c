# A start with no heading prior (issue 12, where relinearization matters): the
# map pose is withheld (kept as the reference), the first 30 s of GNSS fixes are
# noisy (0.5 m per axis, and the receiver says so), and every estimator starts
# from its prior heading (0 rad) with sigma pi: the shared initializer takes the
# position from the first fix and NOT a heading from the first fixes
# (estimator.initial_heading: prior). The heading has to be found from the
# motion, through the nonlinear GNSS/heading coupling.
# The added sigma on top of the RTK 0.02 m: 0.02 * sqrt(626 - 1) = 0.5 m; the
# covariance factor 626 makes the reported sigma 0.02 * sqrt(626) = 0.5004 m.
name: unknown_heading
description: map_pose withheld; no heading prior (sigma pi, heading not taken from the first fixes); gnss 0.5 m noisy in the first 30 s.
seed: 0
withheld: [map_pose]
robot:
  estimator:
    initial_heading: prior
    initial_sigma: {psi: 3.141592653589793}
operations:
  - add_noise: {source: gnss, sigma: [0.5, 0.5], start_s: 0.0, duration_s: 30.0}
  - scale_covariance: {source: gnss, factor: 626.0, sigma: [0.02, 0.02], start_s: 0.0, duration_s: 30.0}
