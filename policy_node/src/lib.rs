//! The REEM-C walking policy, as a library of pure pieces, and the pieces combined in [`tick`].
//!
//! * [`contract`]: load and validate `policy.json` + `policy.safetensors`;
//! * [`mlp`]: the network (normaliser, SiLU MLP, tanh) in f32 with nalgebra;
//! * [`observation`]: sensor messages → samples in policy order → the observation vector;
//! * [`gait_clock`]: the phase and its sin/cos inputs;
//! * [`command`]: velocity command clamping, rate limiting and staleness;
//! * [`safety`]: the WAITING → STANDING → WALKING → DAMPING state machine and target guards;
//! * [`tick`]: one control step combining all of them, with no I/O.

pub mod command;
pub mod contract;
pub mod gait_clock;
pub mod mlp;
pub mod observation;
pub mod safety;
#[doc(hidden)]
pub mod test_support;
pub mod tick;
