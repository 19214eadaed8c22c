# Paper Section VI-A (E1): both absolute sources fused (the paper's third box).
name: e1_both
experiment: E1
description: GNSS, map_pose and proprioceptive sources fused.
operations: []
