# Transport delay and jitter on the absolute sources (stamps shifted by
# 100 ms plus up to 50 ms of uniform jitter), small jitter on the fast sources.
name: latency_jitter
description: gnss and map_pose 100 ms late with 50 ms jitter; encoders and gyro 5 ms jitter.
seed: 0
operations:
  - latency: {sources: [gnss, map_pose], delay_s: 0.10, jitter_s: 0.05}
  - latency: {sources: [encoders, gyro], delay_s: 0.0, jitter_s: 0.005}
