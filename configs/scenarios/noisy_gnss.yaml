# GNSS five times noisier than configured (Yape: sigma_m = 0.02 m), the
# estimator not told: added sigma = 0.02 * sqrt(5^2 - 1) = 0.098 m.
# map_pose is withheld so the GNSS noise is what the estimator sees.
# To tell the estimator, add: - scale_covariance: {source: gnss, factor: 25.0, sigma: [0.02, 0.02]}
name: noisy_gnss
description: map_pose withheld; gnss noise raised to 5x its configured sigma (estimator not told).
seed: 0
withheld: [map_pose]
operations:
  - add_noise: {source: gnss, sigma: [0.098, 0.098]}
