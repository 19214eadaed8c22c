# Congested network: a seeded random fraction of every source's messages is lost.
name: dropped_messages
description: 20 % of encoder and gyro messages and 30 % of gnss and map_pose messages dropped.
seed: 0
operations:
  - drop: {sources: [encoders, gyro], fraction: 0.2}
  - drop: {sources: [gnss, map_pose], fraction: 0.3}
