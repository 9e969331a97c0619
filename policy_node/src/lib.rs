//! The REEM-C walking policy, as a library of pure pieces, and the pieces combined in [`tick`].
//!
//! * [`contract`]: load and validate `policy.json` + `policy.safetensors`;
//! * [`mlp`]: the network (normaliser, SiLU MLP, tanh) in f32 with nalgebra;
//! * [`observation`]: sensor messages → samples in policy order → the observation vector;
//! * [`gait_clock`]: the phase and its sin/cos inputs;
//! * [`command`]: velocity command clamping, rate limiting and staleness;
//! * [`excitation`]: the identification's multi-sine about the default pose (operator `excite`);
//! * [`mjcf`], [`kinematics`], [`imu_check`]: the MJCF's body tree, the legs' forward
//!   kinematics, and the start-up check of the IMU mount against gravity;
//! * [`safety`]: the WAITING → STANDING → WALKING → DAMPING state machine and target guards;
//!   [`safety_table`]: every input × mode, the table the tests and the README read;
//! * [`tick`]: one control step combining all of them, with no I/O;
//! * [`clock`], [`schedule`], [`inbox`]: the controller's clock, when it ticks (real-time
//!   deadlines, the lockstep rules) and how messages reach it, pure and testable;
//! * [`node`] with [`ports`], [`logger`], [`payload`]: the ROS 2 node (DDS, `/rosout`).

// Index loops over parallel fixed-size arrays (lower/upper/scale) read better than zips.
#![allow(clippy::needless_range_loop)]

pub mod clock;
pub mod command;
pub mod config;
pub mod contract;
pub mod estop_log;
pub mod excitation;
pub mod gait_clock;
pub mod imu_check;
pub mod imu_mount;
pub mod inbox;
pub mod kinematics;
pub mod logger;
pub mod mjcf;
pub mod mlp;
pub mod node;
pub mod observation;
pub mod payload;
pub mod ports;
pub mod realtime;
pub mod ros_args;
pub mod ros_names;
pub mod ros_params;
pub mod safety;
pub mod safety_table;
pub mod schedule;
pub mod target_rate;
#[doc(hidden)]
pub mod test_support;
pub mod tick;
pub mod trajectory;
