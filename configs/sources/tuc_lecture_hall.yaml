# Column map of the TUC SLAM dataset's Lecture Hall run (TU Chemnitz; Neubert, Schubert &
# Protzel, RA-L 2019; CC BY-NC-SA 4.0), read by compare.io.csvlog with configs/robots/tuc.yaml:
#     locbench compare ../shared/data/tuc_slam/Lecture_Hall --robot configs/robots/tuc.yaml \
#         --topics configs/sources/tuc_lecture_hall.yaml ...
# {log} is the log path given on the command line (the stem of the two files). Every line
# holds one measurement, its type tag first (column 1), whitespace-separated:
#     odom2  t v_x v_y w var_vx var_vy var_w     (Input, 10 Hz, body-frame twist)
#     loop   t1 t2 score                          (Input, place-recognition candidates: not used)
#     point2 t x y c11 c12 c21 c22                (GT, 5 Hz; the covariances are zeros)
#     angle  t yaw c                              (GT, 5 Hz, same stamps as point2)
format: csv
crop: true                       # the span both files cover (the GT ends 0.2 s before the odometry)
sources:
  encoders:
    # The twist (v_x, w) becomes nominal wheel speeds through the robot's geometry; v_y (up
    # to 0.17 m/s in turns) has no place in a differential-drive model and is not read. The
    # per-line variances are constants (0.0025, 0.0025, 1e-4); to use them instead of the
    # robot config's sigma, add `covariance: {v: 6, w: 8}`.
    file: "{log}_Input.txt"
    line_type: odom2
    fields: 8
    time: 2
    columns: {v: 3, w: 5}
    units: {time: s, v: m/s, w: rad/s}
  map_pose:
    # a map-based-localiser-like absolute pose, as for MRCLAM: the ground truth at 1 Hz (a
    # fifth of its samples, so most scored samples were never fused) plus seeded noise
    from_reference: {rate_hz: 1.0, sigma_xy_m: 0.05, sigma_yaw_rad: 0.02, seed: 0}
reference:
  file: "{log}_GT.txt"
  parts:
    - {line_type: point2, fields: 8, time: 2, columns: {x: 3, y: 4}}
    - {line_type: angle, fields: 4, time: 2, columns: {yaw: 3}}
  units: {time: s, x: m, y: m, yaw: rad}
