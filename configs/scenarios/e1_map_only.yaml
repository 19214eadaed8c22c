# Paper Section VI-A (E1): GNSS is not fused and is kept as the position
# reference (Fig. 5); the map-based pose and the proprioceptive sources are fused.
name: e1_map_only
experiment: E1
description: map_pose and proprioceptive sources fused; gnss withheld as reference.
withheld: [gnss]
operations: []
