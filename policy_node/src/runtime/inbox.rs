//! Messages into the controller, each timed on the controller clock, noting what the lockstep
//! decision needs ([`Arrivals`]). The node's DDS drain and `examples/replay.rs` both feed the
//! controller through here, so they cannot drift apart.

use crate::core::command::{from_twist, CommandError};
use crate::core::observation::SensorError;
use crate::core::safety::{Operator, Request};
use crate::core::tick::Controller;
use crate::runtime::clock::ControllerClock;
use crate::runtime::schedule::Arrivals;
use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::{Twist, TwistStamped};
use msgs::sensor_msgs::{Imu, JointState};
use std::time::Instant;

/// One drain's worth of feeding: the controller, its clock, and what arrived.
pub struct Inbox<'a> {
    pub ctl: &'a mut Controller,
    pub clock: &'a mut ControllerClock,
    pub seen: Arrivals,
}

impl<'a> Inbox<'a> {
    /// `answered`: the stamp of the last lockstep tick (`None` in real time).
    pub fn new(
        ctl: &'a mut Controller,
        clock: &'a mut ControllerClock,
        answered: Option<Time>,
    ) -> Inbox<'a> {
        Inbox {
            ctl,
            clock,
            seen: Arrivals::since(answered),
        }
    }

    /// A `/clock` sample read at `at`.
    pub fn clock(&mut self, t: Time, at: Instant) {
        self.clock.on_clock(t, at);
    }

    pub fn joint_state(&mut self, m: &JointState, at: Instant) -> Result<(), SensorError> {
        let stamp = m.header.stamp;
        self.seen.note_joint_state(stamp);
        let t = self.clock.sensor_time(stamp, at);
        self.ctl
            .on_joint_state(m, t)
            .inspect_err(|_| self.seen.note_rejected(stamp))
    }

    pub fn imu(&mut self, m: &Imu, at: Instant) -> Result<(), SensorError> {
        let stamp = m.header.stamp;
        let t = self.clock.sensor_time(stamp, at);
        self.ctl
            .on_imu(m, t)
            .inspect_err(|_| self.seen.note_rejected(stamp))
    }

    /// A Twist, timed by its arrival.
    pub fn command(&mut self, m: &Twist, at: Instant) -> Result<(), CommandError> {
        let now = self.clock.now(at);
        self.ctl.on_command(from_twist(m), now)
    }

    /// A TwistStamped, timed by its header stamp; `wall_s` is ROS time on the wall clock now.
    pub fn command_stamped(
        &mut self,
        m: &TwistStamped,
        at: Instant,
        wall_s: f64,
    ) -> Result<(), CommandError> {
        let now = self.clock.now(at);
        let stamp = self.clock.header_stamp_to_now(m.header.stamp, now, wall_s);
        self.ctl
            .on_command_stamped(from_twist(&m.twist), stamp, now)
    }

    pub fn base_height(&mut self, z: f64, at: Instant) {
        let now = self.clock.now(at);
        self.ctl.on_base_height(z, now);
    }

    /// An e-stop sample: the relay heard (timed by its arrival), then its level. Returns
    /// whether the level changed.
    pub fn estop(&mut self, engaged: bool, at: Instant) -> bool {
        let now = self.clock.now(at);
        self.ctl.estop_heard(now);
        self.ctl.on_estop(engaged)
    }

    pub fn operator(&mut self, op: Operator) -> Request {
        self.ctl.on_operator(op)
    }

    /// A message on some subscription that could not be decoded.
    pub fn undecodable(&mut self) {
        self.ctl.on_undecodable();
    }
}
