# policy_node on PAL's REEM-C interfaces (docs/DEPLOYING.md): the topics, IMU mount, leg
# controllers and e-stop of a REEM-C (its ROS 1 stack through ros1_bridge, or a ROS 2 port),
# and of `sim_bridge --profile pal`, which speaks the same. Only what differs from
# config/policy_node.yaml is set here.
#
#   policy_node --params-file policy_node/config/reemc_pal.yaml
#   ros2 run … --ros-args --params-file policy_node/config/reemc_pal.yaml   (same file)
#
# Sensors the node does not read but a bag should keep: /left_ankle_ft, /right_ankle_ft
# (geometry_msgs/WrenchStamped in left_sole_link / right_sole_link).
/**:
  ros__parameters:
    policy_dir: weights/reemc_walk_v2
    mode: realtime
    transport: dds              # a ROS 1 REEM-C: ros1, or --transport ros1 (docs/DEPLOYING.md §1)
    # PAL's topics
    joint_states_topic: /joint_states     # all joints; ours are matched by name
    imu_topic: /base_imu                  # sensor_msgs/Imu from imu_sensor_controller
    # The IMU's frame in base_link. PAL's URDF mounts imu_link on base_link at rpy (pi, 0, 0)
    # and PAL's simulation (and sim_bridge --profile pal) reports in imu_link: this value.
    # PAL's hardware driver declares base_link: use [] and imu_frame_id base_link there.
    # Check the frame_id first:
    #   ros2 topic echo /base_imu --field header.frame_id --once
    # A roll or pitch error of the mount shows in gravity: upside down (tilt ~pi) damps at once,
    # a few degrees refuse `walk` (imu_mount_check). A YAW error does not: gravity is the same
    # whatever the IMU's heading, so an x axis pointing backwards passes that check. What
    # catches a yaw mix-up is the frame: samples naming another frame than imu_frame_id refuse
    # `walk`. A yaw error inside one frame (the IMU itself turned on its mount) is caught by
    # neither: docs/DEPLOYING.md has the check to do by hand (turn the robot, watch the sign).
    imu_mount: [3.141592653589793, 0.0, 0.0]
    imu_frame_id: imu_link
    # The robot's model (relative to the working directory: run the node from the repository
    # root). With it the node checks the contract's MJCF hash and, each time STANDING settles,
    # the IMU mount above against gravity from the legs (imu_mount_check: check, limit 2 deg):
    # a REEM-C whose /base_imu frame is not what this file says refuses `walk`.
    # `contract`: the file the policy's contract names (reemc_walk_v2: the model without leg
    # collisions, whose kinematics are reemc.xml's, a test), found from the working directory
    # or above the policy folder.
    mjcf_path: contract
    # The legs' position JointTrajectoryControllers (/<controller>/command), six joints each.
    # PAL's default walking_controller must be stopped first (docs/DEPLOYING.md).
    controller_joints:
      left_leg_controller: [leg_left_1_joint, leg_left_2_joint, leg_left_3_joint,
                            leg_left_4_joint, leg_left_5_joint, leg_left_6_joint]
      right_leg_controller: [leg_right_1_joint, leg_right_2_joint, leg_right_3_joint,
                             leg_right_4_joint, leg_right_5_joint, leg_right_6_joint]
    # std_msgs/Bool, true = engaged: DAMPING at once, latched; `reset` is refused while true.
    # Relay the robot's emergency_stop_state here (docs/DEPLOYING.md).
    estop_topic: /policy/estop
    # The relay's heartbeat: it publishes its level at >= 10 Hz, and no sample for this long
    # (none yet included) is a fault, as stale sensors are: the node does not stand up, and
    # STANDING or WALKING damps. A dead relay must not read as "released". 0 = off.
    estop_timeout_s: 0.5
    # Targets move at most at the URDF's joint velocity limits (leg_version v1).
    target_rate_limit: true
    target_max_rate: []
    # The robot's joints: the policy must command exactly these.
    expected_joints: [leg_left_1_joint, leg_left_2_joint, leg_left_3_joint, leg_left_4_joint,
                      leg_left_5_joint, leg_left_6_joint, leg_right_1_joint, leg_right_2_joint,
                      leg_right_3_joint, leg_right_4_joint, leg_right_5_joint, leg_right_6_joint]
    # A stand up slower than the simulation's default, then wait for the operator's `walk`.
    stand_ramp_s: 4.0
    stand_snap_rad: 0.0                       # a real robot always ramps from its measured pose
    auto_walk: false
