# Topic map of robot_localization's test1.bag (Clearpath Husky), see configs/robots/husky.yaml.
sources:
  encoders:
    # No per-wheel data in the bag: the odometry twist (vx, wz) becomes wheel speeds
    # wR, wL = (vx +- wz T / 2) / R through the nominal geometry, with T the track the
    # controller computed the twist with (0.555 m x 1.875). Its pose is not used.
    topic: /husky_velocity_controller/odom
    type: nav_msgs/msg/Odometry
    track_width_m: 1.0406
    use_covariance: false              # its covariances are constants; use the robot config's sigma
  gyro:
    topic: /imu/data
    type: sensor_msgs/msg/Imu
    # body <- IMU (base_link -> imu_link). The data README quotes roll -pi/2, yaw +pi/2,
    # but robot_localization's launch passes "x y z yaw pitch roll" to
    # static_transform_publisher, i.e. yaw -pi/2, roll +pi/2 ("rotated +90 deg about X,
    # then -90 deg about Z"); the bag confirms it: gravity reads +9.6 m/s^2 on the IMU's +y
    # axis (y is up) and angular_velocity.y correlates +0.85 with the odometry yaw rate
    # (the README's reading gives -0.85). Only the yaw rate is used (orientation is unreliable).
    mounting: {roll_rad: 1.5707963267948966, pitch_rad: 0.0, yaw_rad: -1.5707963267948966}
    # angular_velocity_covariance is the constant 4e-4 (rad/s)^2 (sigma 20 mrad/s), ten times the
    # scatter the gyro shows: use the robot config's sigma, which `locbench tune` identifies
    use_covariance: false
  gnss:
    topic: /fix
    type: sensor_msgs/msg/NavSatFix
    # datum omitted: the first valid fix is the ENU origin
    use_covariance: true               # position_covariance (type APPROXIMATED, 0.64..2.89 m^2)
    min_status: 0                      # skip STATUS_NO_FIX
stamp: header                          # sensor times (the README says so); `receive` for bag time
