# ROS 2 parameters file for policy_node (also usable with `ros2 run --params-file`).
# Every value here is the built-in default, except policy_dir and mode.
policy_node:
  ros__parameters:
    policy_dir: weights/random_init      # folder with policy.json + policy.safetensors
    mode: lockstep                       # realtime | lockstep
    transport: dds                       # dds (ROS 2) | ros1 (a ROS 1 robot's own master: ROS_MASTER_URI; docs/DEPLOYING.md §1)
    use_sim_time: false                  # follow /clock (rosgraph_msgs/Clock)
    node_name: policy_node
    namespace: /
    # topics
    joint_states_topic: /joint_states
    imu_topic: /imu/data
    cmd_vel_topic: /cmd_vel
    cmd_vel_stamped_topic: /cmd_vel_stamped   # "" = not subscribed
    joint_commands_topic: /joint_commands
    publish_forward_commands: false
    forward_commands_topic: /leg_position_controller/commands
    state_topic: /policy/state
    observation_topic: /policy/observation
    action_topic: /policy/action
    operator_topic: /policy/operator          # std_msgs/String: walk | stop | reset
    base_height_topic: ""                     # nav_msgs/Odometry (pose z) for the fall check; "" = off
    state_rate_hz: 10.0
    # safety
    sensor_timeout_s: 0.1
    stand_ramp_s: 2.0
    stand_settle_s: 0.5
    stand_snap_rad: 0.05                      # at the default pose already (rad; the first sample, else the mean of the first 5): no ramp; 0 = always ramp
    auto_walk: true
    max_tilt_rad: -1.0                        # < 0: the contract's safety_hints.max_tilt_rad
    min_base_height_m: -1.0                   # < 0: the contract's safety_hints.min_base_height_m
    damping: soften                           # soften | hold
    # commands
    cmd_timeout_s: 0.5
    cmd_stamp_tolerance_s: 0.1                # how far a TwistStamped may lead our clock (s)
    cmd_max_rate: [1.0, 1.0, 2.0]             # m/s², m/s², rad/s²
    # robot checks
    expected_joints: []                       # the robot's joint names; [] = not checked
    mjcf_path: contract                       # the robot's MJCF: contract = the file the policy names; "" = none (then imu_mount_check must be off to walk)
    # real time (the control loop's thread; each logged, warned and skipped where the OS refuses)
    sched_fifo_priority: 0                    # SCHED_FIFO priority 1..99; 0 = off
    cpu_affinity: []                          # CPUs for the loop, e.g. [1]; [] = any
    lock_memory: false                        # mlockall (current and future pages)
    # a real robot (see config/reemc_pal.yaml)
    imu_mount: []                             # IMU frame in base_link: [] | [roll, pitch, yaw] | [x, y, z, w]
    imu_mount_check: check                    # imu_mount vs gravity from the legs (needs mjcf_path): check | apply | off
    imu_mount_check_limit_deg: 2.0            # check: walk refused beyond this
    imu_mount_check_window_s: 0.5             # gravity averaged this long once STANDING holds the default pose
    imu_frame_id: ""                          # the IMU frame imu_mount is for; another header.frame_id refuses walk; "" = not checked
    # identification (launch_scripts/identify): `excite` on the operator topic plays it while STANDING
    excitation_enabled: false                 # off: `excite` is refused
    excitation_amplitude_rad: 0.03            # peak offset of every leg joint (<= 0.03)
    excitation_duration_s: 12.0               # including the 1 s tapers at both ends
    estop_topic: ""                           # std_msgs/Bool, true = emergency stop; "" = not subscribed
    estop_timeout_s: 0.0                      # the relay's heartbeat: no sample this long = a fault (DAMPING); 0 = off
    target_rate_limit: false                  # limit how fast targets move (on in reemc_pal.yaml)
    target_max_rate: []                       # rad/s; [] = URDF limits (profiles/reemc_velocity_limits.yaml)
    controller_joints: {}                     # {controller: [joints]} -> JointTrajectory on /<controller>/command
