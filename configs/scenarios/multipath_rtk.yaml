# Multipath at RTK sigma (issue 12): the GNSS position jumps 7 m for 5 s, twice,
# while the receiver keeps reporting its RTK covariance (the fix looks perfect),
# and the map pose stays in the input. Gates are on for both absolute sources
# (chi-square at 0.999), as a user who expects multipath would configure them:
# an estimator that honours its gates rejects the jumps and barely moves; one
# that fuses them is pulled metres away. Times are from the log start, inside
# the simulated main run's RTK span (its covered area is the last 40 s).
name: multipath_rtk
description: map_pose fused; gnss jumps 7 m for 5 s at t=100 s and t=160 s at RTK sigma; gates on both sources.
seed: 0
robot:
  sources:
    gnss: {gate_probability: 0.999}
    map_pose: {gate_probability: 0.999}
operations:
  - multipath:
      source: gnss
      jumps:
        - {start_s: 100.0, duration_s: 5.0, offset_m: [7.0, 0.0]}
        - {start_s: 160.0, duration_s: 5.0, offset_m: [-4.949747468305833, 4.949747468305833]}
