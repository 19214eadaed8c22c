# Topic map of the (simulated) Yape bags: which topic is which source, and how
# to read it. Source names are the robot config's (configs/robots/yape.yaml);
# each `type` selects a converter (compare/topicmap.py: CONVERTERS).
sources:
  encoders:
    topic: /joint_states
    type: sensor_msgs/msg/JointState
    right_joint: right_wheel_joint      # picked by name; order and extra joints do not matter
    left_joint: left_wheel_joint
  gyro:
    topic: /imu/data
    type: sensor_msgs/msg/Imu
    mounting: {roll_rad: 0.0, pitch_rad: 0.0, yaw_rad: 0.0}   # body <- IMU
    use_covariance: false                # use the robot config's gyro sigma
  gnss:
    topic: /gnss/fix
    type: sensor_msgs/msg/NavSatFix
    # ENU origin; the simulator's site datum (configs/sim/yape.yaml frames.datum),
    # so that frames.T_work_enu of the robot config applies. Omit it to use the first valid fix.
    datum: {lat_deg: 45.4781, lon_deg: 9.2273, alt_m: 122.0}
    use_covariance: true                 # position_covariance (horizontal block) when its type is known
  map_pose:
    topic: /map_pose
    type: geometry_msgs/msg/PoseStamped
stamp: header                            # header | receive (the bag's record time)
