//! The I/O shell: the node around the core. It moves messages and time; what they mean is
//! decided in [`crate::core`] and [`crate::runtime`].
//!
//! * [`node`]: the two loops (real time, lockstep) over a transport;
//! * [`ports`]: every topic the node reads and writes, what an arriving message does to the
//!   controller, the messages a tick sends, and the [`ports::Transport`] trait;
//! * [`dds`]: the ROS 2 transport (participant, parameters, QoS, subscriptions, publishers);
//! * [`ros1`]: the ROS 1 transport (a rosmaster, TCPROS), the same ports;
//! * [`logger`]: `log` records to stderr and `/rosout`.

pub mod dds;
pub mod logger;
pub mod node;
pub mod ports;
pub mod ros1;
