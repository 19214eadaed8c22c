# GNSS multipath: jumps of several metres for a few seconds, two at fixed
# times and three more drawn from the seeded RNG. map_pose is withheld so the
# jumps are not masked by the map-based pose.
name: multipath
description: map_pose withheld; gnss position jumps of 3-8 m lasting 3-4 s.
seed: 0
withheld: [map_pose]
operations:
  - multipath:
      source: gnss
      jumps:
        - {start_s: 40.0, duration_s: 3.0, offset_m: [5.0, 0.0]}
        - {start_s: 90.0, duration_s: 4.0, offset_m: [-2.0, 6.0]}
      random: {count: 3, duration_s: 3.0, magnitude_m: [3.0, 8.0]}
