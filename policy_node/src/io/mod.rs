//! The I/O shell: the ROS 2 node around the core. It moves messages and time; what they mean is
//! decided in [`crate::core`] and [`crate::runtime`].
//!
//! * [`node`]: the DDS participant and the two loops (real time, lockstep);
//! * [`ports`]: topics, QoS, subscriptions drained into the controller, publishers;
//! * [`logger`]: `log` records to stderr and `/rosout`.

pub mod logger;
pub mod node;
pub mod ports;
