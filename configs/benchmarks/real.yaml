# The shared real logs (see the data folder's README.md: ../shared/data beside the checkout, or
# $LOCBENCH_DATA), each with its committed robot config, topic or column map and sliding windows:
#     locbench benchmark configs/benchmarks/real.yaml -o runs/benchmark [--max-windows 4] [--workers 2]
# All windows are 844 runs (13 + 31 + 62 windows; the smoother's 5.9 M ticks dominate: over an hour of one
# core). The quick form, --max-windows 4 (4 windows a log, evenly spread, first and last kept), is 110 runs:
# 36 min wall, 574 s CPU with --workers 1 on a 2-core machine shared with other jobs. A rerun with more
# windows resumes the runs it shares with a smaller one (DIR/cells).
# Every window withholds every absolute source for 130 s (the paper's outage); configs were tuned on
# [0, 220) s of each log, so windows starting at or after 220 s lie outside the tuning data.
name: real
description: >-
  Husky (robot_localization's test bag, GNSS withheld and scored against the withheld fixes),
  MRCLAM D6 robot 1 and TUC Lecture Hall (map pose from the ground truth withheld; scored against
  the motion-capture / SLAM ground truth).
estimators: [ekf, smoother, dead-reckoning, generic-ekf]
calibrations: [none, selected, paper]
windows: {duration_s: 130, step_s: 20, tuning_end_s: 220, margin_s: 5}
logs:
  - name: husky
    log: husky_test1.bag
    robot: ../robots/husky.yaml
    topics: ../sources/husky.yaml       # topic map: odometry twist, IMU with its mounting rotation, NavSatFix
    scenario: nominal                   # every source as recorded; the windows withhold the GNSS
    get: "the test/test1.bag of the public robot_localization package (BSD, Charles River Analytics)"
  - name: mrclam_D6_R1
    log: mrclam/D6_R1
    robot: ../robots/mrclam.yaml        # no map: the MRCLAM text reader (map pose from the ground truth at 5 Hz)
    scenario: nominal                   # the windows withhold the map pose; scored against the motion capture
    get: "UTIAS MRCLAM dataset, Dataset 6, robot 1: D6_R1_Odometry.dat and D6_R1_Groundtruth.dat in mrclam/"
  - name: tuc_lecture_hall
    log: tuc_slam/Lecture_Hall
    robot: ../robots/tuc.yaml
    topics: ../sources/tuc_lecture_hall.yaml   # column map: odom2 twist, map pose from the ground truth at 1 Hz
    scenario: nominal                   # the windows withhold the map pose; scored against the SLAM ground truth
    get: "TUC SLAM dataset (TU Chemnitz, distributed with libRSF): Lecture_Hall_Input.txt and Lecture_Hall_GT.txt in tuc_slam/"
