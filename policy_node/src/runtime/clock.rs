//! The controller's clock: the one time (`now`, seconds) every input and tick is measured on.
//!
//! Three sources, chosen once from the parameters:
//! * **sensor stamps** (lockstep): a sensor message is timed by its own stamp, and `now` is the
//!   newest stamp seen, so a run depends on its inputs only (deterministic);
//! * **sim time** (real time with `use_sim_time`): the latest `/clock`; when `/clock` has been
//!   silent for longer than the sensor timeout, `now` runs on with the wall clock, because a
//!   stopped simulator would otherwise stop time and stale sensors would never be noticed;
//! * **monotonic** (real time): seconds since the loop started.
//!
//! Pure: the caller passes the monotonic instant of each reading, so every rule is testable.

use crate::core::command::stamp_on_controller_clock;
use crate::runtime::config::{LoopMode, NodeConfig};
use msgs::builtin_interfaces::Time;
use std::time::Instant;

/// Where controller time comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    SensorStamps,
    SimTime,
    Monotonic,
}

#[derive(Debug, Clone)]
pub struct ControllerClock {
    source: Source,
    start: Instant,
    /// `/clock` silent for longer than this (s): fall back to the wall clock.
    silent_after_s: f64,
    newest_stamp: f64,
    sim: Option<Time>,
    sim_changed_at: Instant,
}

impl ControllerClock {
    pub fn new(source: Source, silent_after_s: f64, start: Instant) -> ControllerClock {
        ControllerClock {
            source,
            start,
            silent_after_s,
            newest_stamp: 0.0,
            sim: None,
            sim_changed_at: start,
        }
    }

    /// The clock the parameters ask for (`mode`, `use_sim_time`, `sensor_timeout_s`).
    pub fn for_config(cfg: &NodeConfig, start: Instant) -> ControllerClock {
        let source = match (cfg.mode, cfg.use_sim_time) {
            (LoopMode::Lockstep, _) => Source::SensorStamps,
            (LoopMode::Realtime, true) => Source::SimTime,
            (LoopMode::Realtime, false) => Source::Monotonic,
        };
        ControllerClock::new(source, cfg.safety.sensor_timeout_s, start)
    }

    pub fn source(&self) -> Source {
        self.source
    }

    /// A `/clock` sample read at `at`. Only a new value counts as a sign of life.
    pub fn on_clock(&mut self, t: Time, at: Instant) {
        if self.sim != Some(t) {
            self.sim_changed_at = at;
        }
        self.sim = Some(t);
    }

    /// The time a sensor message stamped `stamp` and read at `at` is fed to the controller:
    /// its stamp in lockstep (which also advances `now`), else `now`.
    pub fn sensor_time(&mut self, stamp: Time, at: Instant) -> f64 {
        match self.source {
            Source::SensorStamps => {
                let t = stamp.as_secs_f64();
                self.newest_stamp = self.newest_stamp.max(t);
                t
            }
            _ => self.now(at),
        }
    }

    /// Controller time at the monotonic instant `at`.
    pub fn now(&self, at: Instant) -> f64 {
        match self.source {
            Source::SensorStamps => self.newest_stamp,
            Source::SimTime => {
                let silent = at
                    .saturating_duration_since(self.sim_changed_at)
                    .as_secs_f64();
                let extra = if silent > self.silent_after_s {
                    silent
                } else {
                    0.0
                };
                self.sim.map_or(0.0, |t| t.as_secs_f64()) + extra
            }
            Source::Monotonic => at.saturating_duration_since(self.start).as_secs_f64(),
        }
    }

    /// Whether ticks may start: on sim time, not before the first `/clock`.
    pub fn ready(&self) -> bool {
        self.source != Source::SimTime || self.sim.is_some()
    }

    /// Whether controller time is ROS time (sensor stamps, `/clock`) rather than the loop's own.
    pub fn is_ros_time(&self) -> bool {
        self.source != Source::Monotonic
    }

    /// A header stamp (ROS time) on this clock at `now`, given ROS time on the wall clock
    /// `wall_s`: the same value on ROS time, else its age carried over (see
    /// [`stamp_on_controller_clock`]).
    pub fn header_stamp_to_now(&self, stamp: Time, now: f64, wall_s: f64) -> f64 {
        let ros_now = (!self.is_ros_time()).then_some(wall_s);
        stamp_on_controller_clock(stamp.as_secs_f64(), now, ros_now)
    }

    /// The stamp of a real-time tick's output: sim time when there is one, else `wall`.
    pub fn output_stamp(&self, wall: Time) -> Time {
        match (self.source, self.sim) {
            (Source::SimTime, Some(t)) => t,
            _ => wall,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    fn t(s: f64) -> Time {
        Time::from_nanos((s * 1e9).round() as i64)
    }

    #[test]
    fn lockstep_time_is_the_newest_sensor_stamp() {
        let t0 = Instant::now();
        let mut c = ControllerClock::new(Source::SensorStamps, 0.1, t0);
        assert_eq!(c.now(t0 + ms(500)), 0.0, "nothing seen yet");
        assert_eq!(c.sensor_time(t(2.0), t0), 2.0);
        assert_eq!(
            c.sensor_time(t(1.5), t0),
            1.5,
            "a message is timed by its own stamp"
        );
        assert_eq!(c.now(t0 + ms(10_000)), 2.0, "wall time does not matter");
        c.on_clock(t(100.0), t0);
        assert_eq!(c.now(t0), 2.0, "/clock does not matter either");
        assert!(c.ready() && c.is_ros_time());
        assert_eq!(c.output_stamp(t(9.0)), t(9.0));
    }

    #[test]
    fn sim_time_follows_clock_and_falls_back_to_the_wall_clock_when_it_goes_silent() {
        let t0 = Instant::now();
        let mut c = ControllerClock::new(Source::SimTime, 0.1, t0);
        assert!(!c.ready(), "no tick before the first /clock");
        assert_eq!(c.output_stamp(t(7.0)), t(7.0), "wall stamp before /clock");
        c.on_clock(t(5.0), t0 + ms(20));
        assert!(c.ready() && c.is_ros_time());
        assert_eq!(c.now(t0 + ms(50)), 5.0);
        assert_eq!(
            c.sensor_time(t(1.0), t0 + ms(50)),
            5.0,
            "sensors timed on arrival"
        );
        assert_eq!(c.output_stamp(t(7.0)), t(5.0));
        // silent for 0.1 s or less: sim time holds
        assert_eq!(c.now(t0 + ms(120)), 5.0);
        // silent for longer: time runs on by the whole silence
        assert!((c.now(t0 + ms(320)) - 5.3).abs() < 1e-9);
        // the same value again is no sign of life
        c.on_clock(t(5.0), t0 + ms(320));
        assert!((c.now(t0 + ms(320)) - 5.3).abs() < 1e-9);
        // a new value is
        c.on_clock(t(5.02), t0 + ms(330));
        assert_eq!(c.now(t0 + ms(340)), 5.02);
    }

    #[test]
    fn monotonic_counts_from_the_start() {
        let t0 = Instant::now();
        let mut c = ControllerClock::new(Source::Monotonic, 0.1, t0);
        assert!(c.ready() && !c.is_ros_time());
        assert!((c.now(t0 + ms(250)) - 0.25).abs() < 1e-12);
        assert!((c.sensor_time(t(99.0), t0 + ms(40)) - 0.04).abs() < 1e-12);
        c.on_clock(t(3.0), t0);
        assert_eq!(
            c.output_stamp(t(8.0)),
            t(8.0),
            "wall stamps without sim time"
        );
        // a header stamp 0.2 s old on the wall clock is 0.2 s old on ours
        let now = c.now(t0 + ms(1000));
        assert!((c.header_stamp_to_now(t(99.8), now, 100.0) - 0.8).abs() < 1e-9);
        assert_eq!(
            c.header_stamp_to_now(Time::ZERO, now, 100.0),
            0.0,
            "unset stays unset"
        );
    }

    #[test]
    fn the_parameters_pick_the_source() {
        let mut cfg = NodeConfig::default();
        let t0 = Instant::now();
        assert_eq!(
            ControllerClock::for_config(&cfg, t0).source(),
            Source::Monotonic
        );
        cfg.use_sim_time = true;
        assert_eq!(
            ControllerClock::for_config(&cfg, t0).source(),
            Source::SimTime
        );
        cfg.mode = LoopMode::Lockstep;
        assert_eq!(
            ControllerClock::for_config(&cfg, t0).source(),
            Source::SensorStamps
        );
        // the command stamps' rule agrees with the config's
        for (mode, sim) in [
            (LoopMode::Realtime, false),
            (LoopMode::Realtime, true),
            (LoopMode::Lockstep, false),
        ] {
            cfg.mode = mode;
            cfg.use_sim_time = sim;
            assert_eq!(
                ControllerClock::for_config(&cfg, t0).is_ros_time(),
                cfg.clock_is_ros_time()
            );
        }
    }
}
