# Late measurements (issue 12): GNSS and the map pose reach the estimator 0.5 s
# after their stamps, plus up to 0.1 s of uniform jitter; the stamps stay true.
# Ticks deliver what ARRIVED in (t_{k-1}, t_k]: an EKF that fuses at arrival
# (late_measurements: apply) uses each fix ~0.55 s stale, one that replays from
# its history (replay) or a smoother that attaches the factor at its stamp does not.
name: late_absolute
description: gnss and map_pose arrive 0.5 s late with up to 0.1 s jitter; stamps true.
seed: 0
operations:
  - delay: {sources: [gnss, map_pose], delay_s: 0.5, jitter_s: 0.1}
