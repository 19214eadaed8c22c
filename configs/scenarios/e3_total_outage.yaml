# Paper Section VI-C (E3): both absolute sources lost from t = 220 s for 130 s;
# the filter runs on encoders and gyro only. Drift is scored at the window's end.
name: e3_total_outage
experiment: E3
description: gnss and map_pose out from t=220 s for 130 s (times from the log start).
operations:
  - outage: {sources: [gnss, map_pose], start_s: 220.0, duration_s: 130.0}
