//! The functional core: every decision the node makes, as pure functions and types.
//!
//! * [`contract`]: load and validate `policy.json` + `policy.safetensors`;
//! * [`mlp`]: the network (normaliser, SiLU MLP, tanh) in f32 with nalgebra;
//! * [`imu`], [`imu_mount`]: the IMU reading (gravity, tilt) and its mount in `base_link`;
//! * [`observation`]: sensor messages → samples in policy order → the observation vector;
//! * [`gait_clock`]: the phase and its sin/cos inputs;
//! * [`command`]: velocity command clamping, rate limiting and staleness;
//! * [`excitation`]: the identification's multi-sine about the default pose (operator `excite`);
//! * [`mjcf`], [`kinematics`], [`imu_check`]: the MJCF's body tree, the legs' forward
//!   kinematics, and the start-up check of the IMU mount against gravity;
//! * [`safety`]: the WAITING → STANDING → WALKING → DAMPING state machine and target guards;
//!   [`safety_table`]: every input × mode, the table the tests and the README read;
//! * [`stand`]: STANDING's ramp, snap and settle, and what it gates (the IMU check, `walk`);
//! * [`target_rate`]: the joints' velocity limits on the targets;
//! * [`trajectory`]: targets as `JointTrajectory` messages, one per controller;
//! * [`payload`], [`estop_log`]: untrusted text and e-stop changes, bounded for the log;
//! * [`tick`]: one control step combining all of them.

pub mod command;
pub mod contract;
pub mod estop_log;
pub mod excitation;
pub mod gait_clock;
pub mod imu;
pub mod imu_check;
pub mod imu_mount;
pub mod kinematics;
pub mod mjcf;
pub mod mlp;
pub mod observation;
pub mod payload;
pub mod safety;
pub mod safety_table;
pub mod stand;
pub mod target_rate;
pub mod tick;
pub mod trajectory;
