# Paper Section VI-A (E1): loss of one absolute pose source. The map-based
# pose (Cartographer) is not fused; it is kept as the reference to score
# against (position and yaw), as in the paper's Fig. 4.
name: e1_gnss_only
experiment: E1
description: GNSS and proprioceptive sources fused; map_pose withheld as reference.
withheld: [map_pose]
operations: []
