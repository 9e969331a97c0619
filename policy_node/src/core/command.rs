//! The velocity command `(vx, vy, yaw_rate)`: clamped to the contract's ranges, rate limited,
//! and brought to zero when `/cmd_vel` goes stale.

use crate::core::contract::CommandSpec;
use msgs::geometry_msgs::Twist;

/// Tunables (node parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandParams {
    /// A command older than this (s) is treated as zero.
    pub timeout_s: f64,
    /// Largest change per second of `vx, vy, yaw_rate` (m/s², m/s², rad/s²).
    pub max_rate: [f64; 3],
    /// How far (s) a TwistStamped's stamp may lead the node's clock: hosts' clocks differ
    /// (chrony keeps them within milliseconds) and a sender's tick may lead ours.
    pub stamp_tolerance_s: f64,
}

impl Default for CommandParams {
    fn default() -> Self {
        CommandParams {
            timeout_s: 0.5,
            max_rate: [1.0, 1.0, 2.0],
            stamp_tolerance_s: 0.1,
        }
    }
}

/// Why a command message was ignored.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    #[error("command {0:?} is not finite; ignored")]
    NonFinite([f64; 3]),
    #[error(
        "TwistStamped is stamped {ahead:.3} s ahead of the node's clock; ignored \
         (is its publisher on the same clock? use_sim_time, chrony)"
    )]
    FromTheFuture { stamp: f64, ahead: f64 },
    #[error(
        "TwistStamped is stamped {age:.3} s ago, past the command timeout; ignored{}",
        if *age > OTHER_CLOCK_S { " (is its publisher on the same clock? use_sim_time)" } else { "" }
    )]
    TooOld { stamp: f64, age: f64 },
    #[error(
        "TwistStamped is stamped {:.3} s before the command in use; ignored (reordered)",
        latest - stamp
    )]
    OutOfOrder { stamp: f64, latest: f64 },
}

/// A stamp this far in the past is more likely another clock than a slow network.
const OTHER_CLOCK_S: f64 = 60.0;

/// `(vx, vy, yaw_rate)` from a Twist: `linear.x`, `linear.y`, `angular.z`. Other fields unused.
pub fn from_twist(t: &Twist) -> [f64; 3] {
    [t.linear.x, t.linear.y, t.angular.z]
}

/// A header stamp (ROS time) on the controller's clock `now`. `ros_now` is ROS time now where
/// the controller's clock is not ROS time (the wall-clock loop counts from its start): the
/// stamp's age carries over. A zero stamp means unset and stays zero.
pub fn stamp_on_controller_clock(stamp: f64, now: f64, ros_now: Option<f64>) -> f64 {
    match ros_now {
        Some(ros) if stamp != 0.0 => now - (ros - stamp),
        _ => stamp,
    }
}

/// Which refused commands to log: the first of each kind until a command is accepted again, so
/// a publisher on the wrong clock does not flood the log (the counters count every refusal).
#[derive(Debug, Default)]
pub struct RefusalLog {
    logged: Vec<std::mem::Discriminant<CommandError>>,
}

impl RefusalLog {
    /// Whether this outcome of `set` / `set_stamped` should be logged.
    pub fn should_log(&mut self, outcome: &Result<(), CommandError>) -> bool {
        match outcome {
            Ok(()) => {
                self.logged.clear();
                false
            }
            Err(e) => {
                let kind = std::mem::discriminant(e);
                let new = !self.logged.contains(&kind);
                if new {
                    self.logged.push(kind);
                }
                new
            }
        }
    }
}

#[derive(Debug, Clone)]
pub struct CommandFilter {
    spec: CommandSpec,
    params: CommandParams,
    /// Last accepted raw command and when it arrived (controller clock, s).
    latest: Option<([f64; 3], f64)>,
    current: [f64; 3],
}

impl CommandFilter {
    pub fn new(spec: CommandSpec, params: CommandParams) -> CommandFilter {
        CommandFilter {
            spec,
            params,
            latest: None,
            current: [0.0; 3],
        }
    }

    /// Accept a new raw command received at `now`. Non-finite commands are refused (the previous
    /// one stays, and ages out as usual).
    pub fn set(&mut self, raw: [f64; 3], now: f64) -> Result<(), CommandError> {
        if raw.iter().any(|v| !v.is_finite()) {
            return Err(CommandError::NonFinite(raw));
        }
        self.latest = Some((raw, now));
        Ok(())
    }

    /// Accept a TwistStamped: it is timed by its header stamp (on the controller's clock), so
    /// a command that waited in a queue ages from when it was sent, and replays time commands as
    /// they were recorded. A zero stamp (publishers that leave it unset) is timed by arrival,
    /// like a Twist. Refused, in this order: non-finite, stamped more than `stamp_tolerance_s`
    /// ahead of `now`, already past the timeout, older than the command in use. A refusal
    /// keeps the command in use, which ages out as usual.
    pub fn set_stamped(&mut self, raw: [f64; 3], stamp: f64, now: f64) -> Result<(), CommandError> {
        if stamp == 0.0 || raw.iter().any(|v| !v.is_finite()) {
            return self.set(raw, now);
        }
        if stamp > now + self.params.stamp_tolerance_s {
            return Err(CommandError::FromTheFuture {
                stamp,
                ahead: stamp - now,
            });
        }
        let age = now - stamp;
        if age > self.params.timeout_s {
            return Err(CommandError::TooOld { stamp, age });
        }
        if let Some((_, latest)) = self.latest {
            if stamp < latest {
                return Err(CommandError::OutOfOrder { stamp, latest });
            }
        }
        // a stamp just ahead of our clock counts as now: it must not outlive the timeout
        self.set(raw, stamp.min(now))
    }

    /// Whether the last command is older than the timeout (or there is none).
    pub fn is_stale(&self, now: f64) -> bool {
        match self.latest {
            Some((_, t)) => now - t > self.params.timeout_s,
            None => true,
        }
    }

    /// The clamped command the filter is heading for at `now`.
    pub fn target(&self, now: f64) -> [f64; 3] {
        match self.latest {
            Some((raw, _)) if !self.is_stale(now) => {
                std::array::from_fn(|i| raw[i].clamp(self.spec.lower[i], self.spec.upper[i]))
            }
            _ => [0.0; 3],
        }
    }

    /// Advance by one control step of `dt` seconds and return the command to use.
    pub fn update(&mut self, now: f64, dt: f64) -> [f64; 3] {
        let target = self.target(now);
        for i in 0..3 {
            let step = self.params.max_rate[i] * dt;
            let c = self.current[i] + (target[i] - self.current[i]).clamp(-step, step);
            self.current[i] = c.clamp(self.spec.lower[i], self.spec.upper[i]);
        }
        self.current
    }

    /// The command currently in use.
    pub fn current(&self) -> [f64; 3] {
        self.current
    }

    /// Start again from zero (when WALKING begins).
    pub fn reset(&mut self) {
        self.current = [0.0; 3];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> CommandSpec {
        CommandSpec {
            lower: [-0.3, -0.3, -0.5],
            upper: [1.0, 0.3, 0.5],
            scale: [2.0, 2.0, 0.25],
        }
    }

    fn filter() -> CommandFilter {
        CommandFilter::new(
            spec(),
            CommandParams {
                timeout_s: 0.5,
                max_rate: [1.0, 1.0, 2.0],
                stamp_tolerance_s: 0.1,
            },
        )
    }

    #[test]
    fn clamps_to_contract_ranges() {
        let mut f = filter();
        f.set([5.0, -5.0, 9.0], 0.0).unwrap();
        assert_eq!(f.target(0.0), [1.0, -0.3, 0.5]);
        f.set([-5.0, 5.0, -9.0], 0.0).unwrap();
        assert_eq!(f.target(0.0), [-0.3, 0.3, -0.5]);
        f.set([0.2, 0.1, -0.1], 0.0).unwrap();
        assert_eq!(f.target(0.0), [0.2, 0.1, -0.1]);
    }

    #[test]
    fn rate_limited() {
        let mut f = filter();
        f.set([1.0, 0.3, 0.5], 0.0).unwrap();
        let dt = 0.02;
        let c = f.update(0.0, dt);
        assert!(
            (c[0] - 0.02).abs() < 1e-12
                && (c[1] - 0.02).abs() < 1e-12
                && (c[2] - 0.04).abs() < 1e-12
        );
        let mut t = 0.0;
        for _ in 0..100 {
            t += dt;
            f.set([1.0, 0.3, 0.5], t).unwrap();
            let prev = f.current();
            let c = f.update(t, dt);
            for i in 0..3 {
                assert!((c[i] - prev[i]).abs() <= f.params.max_rate[i] * dt + 1e-12);
            }
        }
        assert_eq!(f.current(), [1.0, 0.3, 0.5]);
    }

    #[test]
    fn stale_goes_to_zero_smoothly() {
        let mut f = filter();
        let mut t = 0.0;
        for _ in 0..60 {
            f.set([1.0, 0.0, 0.0], t).unwrap();
            f.update(t, 0.02);
            t += 0.02;
        }
        let before = f.current()[0];
        assert!(before > 0.9);
        // no more messages: fresh until 0.5 s after the last one, then ramps to zero
        let last_msg = t - 0.02;
        while t <= last_msg + 0.5 {
            f.update(t, 0.02);
            t += 0.02;
        }
        assert!(f.is_stale(t));
        assert_eq!(f.target(t), [0.0; 3]);
        let c1 = f.update(t, 0.02)[0];
        assert!(
            c1 < f.current()[0] + 1e-12 && c1 > 0.0,
            "decays at the rate limit, not a jump"
        );
        for _ in 0..100 {
            t += 0.02;
            f.update(t, 0.02);
        }
        assert_eq!(f.current(), [0.0; 3]);
    }

    #[test]
    fn never_received_is_zero_and_nonfinite_refused() {
        let mut f = filter();
        assert!(f.is_stale(0.0));
        assert_eq!(f.update(0.0, 0.02), [0.0; 3]);
        f.set([0.5, 0.0, 0.0], 0.0).unwrap();
        assert!(matches!(
            f.set([f64::NAN, 0.0, 0.0], 0.01),
            Err(CommandError::NonFinite(_))
        ));
        assert!(f.set([0.0, f64::INFINITY, 0.0], 0.01).is_err());
        assert_eq!(f.target(0.01), [0.5, 0.0, 0.0], "previous command kept");
        f.reset();
        assert_eq!(f.current(), [0.0; 3]);
    }

    #[test]
    fn stamped_commands_are_timed_by_their_stamp() {
        let mut f = filter();
        // sent 0.4 s before it arrived: fresh for 0.1 s more, not 0.5
        f.set_stamped([0.5, 0.0, 0.0], 9.6, 10.0).unwrap();
        assert!(!f.is_stale(10.09) && f.is_stale(10.11));
        // an unset stamp is timed by arrival
        f.set_stamped([0.4, 0.0, 0.0], 0.0, 10.2).unwrap();
        assert_eq!(f.target(10.6), [0.4, 0.0, 0.0]);
        // a reordered older one does not replace it
        let e = f.set_stamped([1.0, 0.0, 0.0], 10.1, 10.3).unwrap_err();
        assert!(matches!(e, CommandError::OutOfOrder { .. }), "{e}");
        assert_eq!(f.target(10.3), [0.4, 0.0, 0.0]);
        // a wall-clock stamp against sim time is refused, naming the clocks
        let e = f.set_stamped([1.0, 0.0, 0.0], 1.7e9, 10.3).unwrap_err();
        assert!(matches!(e, CommandError::FromTheFuture { .. }));
        assert!(e.to_string().contains("same clock"), "{e}");
        // ... and so is a sim-time stamp against the wall clock's, not called reordered
        let e = f
            .set_stamped([1.0, 0.0, 0.0], 10.3 - 1.7e9, 10.3)
            .unwrap_err();
        assert!(matches!(e, CommandError::TooOld { .. }), "{e}");
        assert!(e.to_string().contains("same clock"), "{e}");
        // within the tolerance ahead is accepted, timed as now: it ages out on time
        f.set_stamped([0.3, 0.0, 0.0], 10.35, 10.3).unwrap();
        assert_eq!(f.target(10.3), [0.3, 0.0, 0.0]);
        assert!(!f.is_stale(10.8) && f.is_stale(10.81));
        // already past the timeout: refused (no clock hint for a slow network)
        let e = f.set_stamped([1.0, 0.0, 0.0], 10.35, 11.0).unwrap_err();
        assert!(matches!(e, CommandError::TooOld { .. }), "{e}");
        assert!(!e.to_string().contains("same clock"), "{e}");
        assert!(f.is_stale(11.0));
        // non-finite is refused as such whatever the stamp
        for stamp in [0.0, 10.32, 1.7e9, 1.0] {
            assert!(matches!(
                f.set_stamped([f64::NAN, 0.0, 0.0], stamp, 10.32),
                Err(CommandError::NonFinite(_))
            ));
        }
    }

    #[test]
    fn stamps_move_to_the_controller_clock() {
        // sim time or lockstep: the controller runs on ROS time already
        assert_eq!(stamp_on_controller_clock(12.5, 12.6, None), 12.5);
        // wall clock: 0.1 s old in ROS time is 0.1 s old on the loop's clock
        let s = stamp_on_controller_clock(1.7e9 - 0.1, 3.0, Some(1.7e9));
        assert!((s - 2.9).abs() < 1e-6, "{s}");
        assert_eq!(
            stamp_on_controller_clock(0.0, 3.0, Some(1.7e9)),
            0.0,
            "unset stays unset"
        );
    }

    #[test]
    fn refusals_are_logged_once_per_kind_until_one_is_accepted() {
        let mut log = RefusalLog::default();
        let future = || {
            Err(CommandError::FromTheFuture {
                stamp: 9.0,
                ahead: 9.0,
            })
        };
        let nan = || Err(CommandError::NonFinite([f64::NAN; 3]));
        assert!(log.should_log(&future()));
        assert!(!log.should_log(&future()));
        assert!(log.should_log(&nan()));
        assert!(!log.should_log(&future()) && !log.should_log(&nan()));
        assert!(!log.should_log(&Ok(())));
        assert!(
            log.should_log(&future()),
            "logged again after an accepted command"
        );
    }

    #[test]
    fn twist_mapping() {
        let mut t = Twist::default();
        t.linear.x = 0.1;
        t.linear.y = 0.2;
        t.linear.z = 9.0;
        t.angular.x = 9.0;
        t.angular.z = 0.3;
        assert_eq!(from_twist(&t), [0.1, 0.2, 0.3]);
    }
}
