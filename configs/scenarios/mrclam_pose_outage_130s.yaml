# The paper's outage protocol on the MRCLAM log: the map pose (the only absolute source)
# is withheld from t = 220 s for 130 s; scored against the full-rate ground truth.
name: mrclam_pose_outage_130s
description: map_pose out from t=220 s for 130 s; score against the motion-capture ground truth.
operations:
  - outage: {source: map_pose, start_s: 220.0, duration_s: 130.0}
