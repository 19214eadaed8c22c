# The paper's protocol on the real Husky log (../shared/data/husky_test1.bag): GNSS
# (its only absolute source) is fused outside the window and withheld inside it, from
# t = 220 s for 130 s; the drift is scored against the withheld fixes in the window.
name: husky_gnss_outage_130s
description: gnss out from t=220 s for 130 s; score against the fixes inside the window.
operations:
  - outage: {source: gnss, start_s: 220.0, duration_s: 130.0}
