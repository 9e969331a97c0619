//! The REEM-C walking policy: a functional core, the runtime that decides when it runs, and a
//! thin I/O shell. Each layer uses only the ones before it (`tests/layers.rs` checks this, and
//! that no module imports another in a circle):
//!
//! * [`core`]: pure pieces, no clock reads and no DDS: the policy contract and MLP, the
//!   observation, the gait clock, commands, the safety state machine, one control step
//!   ([`core::tick`]);
//! * [`runtime`]: the node's configuration (ROS arguments and parameters), the controller's
//!   clock, when it ticks and how messages reach it, and the real-time settings;
//! * [`io`]: the ROS 2 node itself: DDS ports, the loops and `/rosout`.

// Index loops over parallel fixed-size arrays (lower/upper/scale) read better than zips.
#![allow(clippy::needless_range_loop)]

pub mod core;
pub mod io;
pub mod runtime;
#[doc(hidden)]
pub mod test_support;
