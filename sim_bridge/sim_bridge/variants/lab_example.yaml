# Every field a variant file may set, at the values of a plausible lab robot. Omitted fields
# stay at the MJCF's. Names are checked against the MJCF (unknown body or joint: an error).
name: lab_example
payload_kg: 4.0                 # a battery pack, at base_link's centre of mass
payload_body: base_link
mass_scale: 1.0                 # every body's mass and inertia
body_mass_scale: {leg_left_4_link: 1.05, leg_right_4_link: 1.05}
kp_scale: 0.9                   # every leg servo
kd_scale: 1.1
joint_gain_scale: {leg_left_5_joint: [0.8, 1.0]}   # kp x, kd x, on top
gains: null                     # or [kp, kd] for every leg joint
effort_limits: mjcf             # mjcf | urdf
effort_blend: null              # 0 = URDF .. 1 = MJCF per joint; overrides effort_limits
effort_scale: 1.0
imu_rpy_deg: [1.0, -0.5, 0.0]   # IMU frame in base_link (ROS fixed-axis rpy)
gyro_bias: [0.002, -0.001, 0.0] # rad/s, IMU frame
accel_bias: [0.05, 0.0, 0.0]    # m/s^2, IMU frame
encoder_offsets: {leg_left_3_joint: 0.01}   # rad added to the reported position
latency_periods: 1.0            # sensor -> target, in control periods
friction: 0.8                   # floor; null = the MJCF's
noise_scale: 1.0                # x box.TRAINING_NOISE
