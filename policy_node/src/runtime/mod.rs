//! The runtime: how the node is configured and when the core runs, decided without I/O so the
//! tests and `examples/replay.rs` drive it exactly as the node does.
//!
//! * [`ros_args`], [`ros_names`], [`ros_params`]: ROS 2's command line, names and parameters;
//! * [`config`]: the node's parameters, checked; [`builder`]: the controller built from them
//!   (the one place: the node, the replay and the tests);
//! * [`clock`], [`schedule`], [`inbox`]: the controller's clock, when it ticks (real-time
//!   deadlines, the lockstep rules) and how messages reach it;
//! * [`realtime`]: locked memory, CPU affinity and `SCHED_FIFO`, each optional.

pub mod builder;
pub mod clock;
pub mod config;
pub mod inbox;
pub mod realtime;
pub mod ros_args;
pub mod ros_names;
pub mod ros_params;
pub mod schedule;
