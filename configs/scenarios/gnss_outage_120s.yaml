# GNSS-only localization with a 120 s GNSS outage (e.g. indoors): map_pose is
# withheld, so the window is a total outage of absolute sources.
name: gnss_outage_120s
description: map_pose withheld; gnss out from t=60 s for 120 s.
withheld: [map_pose]
operations:
  - outage: {source: gnss, start_s: 60.0, duration_s: 120.0}
