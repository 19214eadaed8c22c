# Regression figures of the real logs in ../shared/data: the values the committed code and
# configs produce, each with the band it may move in. tests/integration/test_real_logs.py recomputes every
# figure (tests/real_log_figures.py says how) and compares it with this file.
#
# Do not edit values by hand. After an intended change, run
#     python tests/update_baselines.py [GROUP ...]
# which recomputes the figures and rewrites this file, and review the diff: one line per
# figure that moved.
#
# value: as measured (4 significant digits); tolerance: rel (fraction of |value|) or abs (in
# the figure's unit); better: lower | higher | none. Beyond the band on the worse side (or on
# either side for none) the test fails; on the better side it passes with a warning
# (BaselineImprovement) until the new value is recorded. Tolerances and directions are
# reviewed here; the update command keeps them.

husky.data.yaw_rate_ratio_total:
  what: "husky_test1.bag data: IMU / odometry-twist total heading change over the bag [-]"
  group: husky_track_fit
  value: 1.04
  tolerance: {abs: 0.01}
  better: none

husky.data.yaw_rate_ratio_turns:
  what: "husky_test1.bag data: IMU / odometry-twist yaw rate, LSQ with a bias over 10 s windows that turn > 0.3 rad [-]"
  group: husky_track_fit
  value: 1.069
  tolerance: {abs: 0.01}
  better: none

husky.dead-reckoning.window_rmse_m:
  what: "dead-reckoning (reference estimator), husky_test1.bag, GNSS withheld 220-350 s: position RMSE vs the withheld fixes [m]"
  group: husky_references
  value: 21.75
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.cal_off.drift_m:
  what: "EKF without calibration (radii and bias nominal), husky_test1.bag, GNSS withheld 220-350 s: error vs GNSS at the end of the window [m]"
  group: husky_ekf
  value: 6.095
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.cal_off.window_max_m:
  what: "EKF without calibration (radii and bias nominal), husky_test1.bag, GNSS withheld 220-350 s: largest error vs a withheld fix [m]"
  group: husky_ekf
  value: 7.765
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.cal_off.window_rmse_m:
  what: "EKF without calibration (radii and bias nominal), husky_test1.bag, GNSS withheld 220-350 s: position RMSE vs the withheld fixes [m]"
  group: husky_ekf
  value: 4.244
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.cal_on.drift_m:
  what: "EKF with calibration, husky_test1.bag, GNSS withheld 220-350 s: error vs GNSS at the end of the window [m]"
  group: husky_ekf
  value: 21.81
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.cal_on.window_max_m:
  what: "EKF with calibration, husky_test1.bag, GNSS withheld 220-350 s: largest error vs a withheld fix [m]"
  group: husky_ekf
  value: 21.97
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.cal_on.window_rmse_m:
  what: "EKF with calibration, husky_test1.bag, GNSS withheld 220-350 s: position RMSE vs the withheld fixes [m]"
  group: husky_ekf
  value: 12.5
  tolerance: {rel: 0.03}
  better: lower

husky.ekf.odometry_only.end_distance_m:
  what: "EKF on encoders + gyro only (no GNSS), husky_test1.bag: distance of the end point from the start [m] (the GNSS fixes end 13.5 m from the start)"
  group: husky_odometry
  value: 13.06
  tolerance: {abs: 0.5}
  better: none

husky.generic-ekf.window_rmse_m:
  what: "generic-ekf (reference estimator), husky_test1.bag, GNSS withheld 220-350 s: position RMSE vs the withheld fixes [m]"
  group: husky_references
  value: 4.41
  tolerance: {rel: 0.03}
  better: lower

husky.smoother.cal_off.drift_m:
  what: "iSAM2 smoother without calibration, husky_test1.bag, GNSS withheld 220-350 s: error vs GNSS at the end of the window [m]"
  group: husky_smoother
  value: 6.087
  tolerance: {rel: 0.03}
  better: lower

husky.smoother.cal_off.window_rmse_m:
  what: "iSAM2 smoother without calibration, husky_test1.bag, GNSS withheld 220-350 s: position RMSE vs the withheld fixes [m]"
  group: husky_smoother
  value: 4.221
  tolerance: {rel: 0.03}
  better: lower

mrclam.ekf.cal_off.drift_m:
  what: "EKF without calibration (radii and bias nominal), MRCLAM D6 robot 1, map pose withheld 220-350 s: position error at the end of the window [m]"
  group: mrclam_ekf
  value: 0.9675
  tolerance: {rel: 0.03}
  better: lower

mrclam.ekf.cal_off.rmse_m:
  what: "EKF without calibration (radii and bias nominal), MRCLAM D6 robot 1, map pose withheld 220-350 s: position RMSE vs motion capture, whole run [m]"
  group: mrclam_ekf
  value: 0.2215
  tolerance: {rel: 0.03}
  better: lower

mrclam.ekf.cal_off.yaw_drift_deg:
  what: "EKF without calibration (radii and bias nominal), MRCLAM D6 robot 1, map pose withheld 220-350 s: yaw error at the end of the window [deg]"
  group: mrclam_ekf
  value: 56.16
  tolerance: {rel: 0.03}
  better: lower

mrclam.ekf.cal_on.drift_m:
  what: "EKF with calibration, MRCLAM D6 robot 1, map pose withheld 220-350 s: position error at the end of the window [m]"
  group: mrclam_ekf
  value: 0.4438
  tolerance: {rel: 0.03}
  better: lower

mrclam.ekf.cal_on.final_track_m:
  what: "EKF with calibration, MRCLAM D6 robot 1, map pose withheld 220-350 s: estimated effective track at the end [m] (nominal 0.258 m; it absorbs the commanded-vs-real yaw rate)"
  group: mrclam_ekf
  value: 0.2704
  tolerance: {abs: 0.005}
  better: none

mrclam.ekf.cal_on.rmse_m:
  what: "EKF with calibration, MRCLAM D6 robot 1, map pose withheld 220-350 s: position RMSE vs motion capture, whole run [m]"
  group: mrclam_ekf
  value: 0.2521
  tolerance: {rel: 0.03}
  better: lower

mrclam.ekf.cal_on.yaw_drift_deg:
  what: "EKF with calibration, MRCLAM D6 robot 1, map pose withheld 220-350 s: yaw error at the end of the window [deg]"
  group: mrclam_ekf
  value: 25.53
  tolerance: {rel: 0.03}
  better: lower

tuc.ekf.cal_off.drift_m:
  what: "EKF without calibration (radii and bias nominal), TUC Lecture Hall, map pose withheld 220-350 s: position error at the end of the window [m]"
  group: tuc_ekf
  value: 3.709
  tolerance: {rel: 0.03}
  better: lower

tuc.ekf.cal_off.rmse_m:
  what: "EKF without calibration (radii and bias nominal), TUC Lecture Hall, map pose withheld 220-350 s: position RMSE vs the ground truth, whole run [m]"
  group: tuc_ekf
  value: 0.7699
  tolerance: {rel: 0.03}
  better: lower

tuc.ekf.cal_off.yaw_drift_deg:
  what: "EKF without calibration (radii and bias nominal), TUC Lecture Hall, map pose withheld 220-350 s: yaw error at the end of the window [deg]"
  group: tuc_ekf
  value: 35.14
  tolerance: {rel: 0.03}
  better: lower

tuc.ekf.cal_on.drift_m:
  what: "EKF with calibration, TUC Lecture Hall, map pose withheld 220-350 s: position error at the end of the window [m]"
  group: tuc_ekf
  value: 1.983
  tolerance: {rel: 0.03}
  better: lower

tuc.ekf.cal_on.rmse_m:
  what: "EKF with calibration, TUC Lecture Hall, map pose withheld 220-350 s: position RMSE vs the ground truth, whole run [m]"
  group: tuc_ekf
  value: 0.5372
  tolerance: {rel: 0.03}
  better: lower

tuc.ekf.cal_on.yaw_drift_deg:
  what: "EKF with calibration, TUC Lecture Hall, map pose withheld 220-350 s: yaw error at the end of the window [deg]"
  group: tuc_ekf
  value: 15.09
  tolerance: {rel: 0.03}
  better: lower
