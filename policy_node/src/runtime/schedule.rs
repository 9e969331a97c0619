//! When the controller ticks (DESIGN §5), as pure decisions the node's two loops act on.
//!
//! * [`Deadlines`] (real time): absolute deadlines at the contract period on the monotonic
//!   clock; a tick later than one period counts an overrun and skips the deadlines it missed,
//!   so the loop never bursts to catch up.
//! * [`Lockstep`]: one tick per sensor stamp, with the rules that keep the peer (the bridge)
//!   from waiting on an answer that will not come: a rejected input while active is answered
//!   at once, a stream that runs ahead of the other is answered as stale, and a tick the peer
//!   sends again (its answer, or the sample, was lost) is answered again, unchanged.

use crate::core::safety::Mode;
use crate::core::tick::Controller;
use msgs::builtin_interfaces::Time;
use serde::Serialize;
use std::time::{Duration, Instant};

/// How long before a real-time deadline the wait returns, to finish it with a precise sleep
/// (epoll rounds its timeout to whole milliseconds).
pub const EARLY_WAKE: Duration = Duration::from_micros(1500);

/// Counters of the loop itself (`/policy/state` → `loop`).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LoopStats {
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub publish_errors: u64,
    pub max_tick_us: u64,
    /// Lockstep: answers sent again because the peer re-sent a tick already answered.
    pub repeated_answers: u64,
    /// Real time: ticks run at once on an engaged e-stop, between deadlines (its damping
    /// targets go out when the sample arrives, not at the next deadline).
    pub estop_ticks: u64,
    /// Real time: engaged e-stops whose sample came in the drain just before a deadline, so
    /// the deadline's own tick, run right after that drain, damped. Together with
    /// `estop_ticks` this counts every e-stop the loop damped on arrival; which of the two
    /// takes a given sample is only a question of when it came.
    pub estop_deadline_ticks: u64,
    /// Real time, per tick: how late the loop woke after its deadline …
    pub wake_late_us: MicrosHistogram,
    /// … and how long the drain before the tick took. Together they are the tick's start
    /// error (what its `/joint_commands` stamp shows): where a late tick's time went.
    pub drain_us: MicrosHistogram,
    /// Messages the transport dropped because the loop fell behind (ROS 1: lagged
    /// subscribers).
    pub transport_dropped: u64,
}

/// Durations counted in fixed bins (µs); `/policy/state` shows `{"upper_us": [...], "counts":
/// [...]}`, the last count for everything at or above the last bound.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct MicrosHistogram {
    pub counts: [u64; HISTOGRAM_UPPER_US.len() + 1],
}

/// Upper bounds (exclusive, µs) of [`MicrosHistogram`]'s bins.
pub const HISTOGRAM_UPPER_US: [u64; 7] = [10, 20, 50, 100, 200, 500, 1000];

impl MicrosHistogram {
    pub fn add(&mut self, d: Duration) {
        let us = u64::try_from(d.as_micros()).unwrap_or(u64::MAX);
        let bin = HISTOGRAM_UPPER_US
            .iter()
            .position(|&upper| us < upper)
            .unwrap_or(HISTOGRAM_UPPER_US.len());
        self.counts[bin] += 1;
    }
}

impl Serialize for MicrosHistogram {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeStruct;
        let mut m = s.serialize_struct("MicrosHistogram", 2)?;
        m.serialize_field("upper_us", &HISTOGRAM_UPPER_US)?;
        m.serialize_field("counts", &self.counts)?;
        m.end()
    }
}

/// What a real-time wake-up should do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Due {
    /// The deadline has not come.
    Not,
    /// Tick now.
    Tick,
    /// A deadline passed but the clock is not ready (no `/clock` yet); `first` the first time.
    WaitingForClock { first: bool },
}

/// Absolute deadlines at a fixed period.
#[derive(Debug, Clone)]
pub struct Deadlines {
    period: Duration,
    next: Instant,
    warned_not_ready: bool,
}

impl Deadlines {
    /// The first deadline is one period after `start`.
    pub fn new(period: Duration, start: Instant) -> Deadlines {
        Deadlines {
            period,
            next: start + period,
            warned_not_ready: false,
        }
    }

    pub fn next(&self) -> Instant {
        self.next
    }

    /// How long to wait for messages at `now` (returns [`EARLY_WAKE`] before the deadline).
    pub fn wait_timeout(&self, now: Instant) -> Duration {
        self.next
            .saturating_duration_since(now)
            .saturating_sub(EARLY_WAKE)
    }

    /// The precise sleep that finishes the wait at `now`, if the deadline is that close.
    pub fn rest(&self, now: Instant) -> Option<Duration> {
        let rem = self.next.saturating_duration_since(now);
        (!rem.is_zero() && rem <= EARLY_WAKE).then_some(rem)
    }

    /// At `now`: whether the deadline has come; if so, move on to the next one, counting an
    /// overrun (and the deadlines skipped) when more than a period late.
    pub fn due(&mut self, now: Instant, clock_ready: bool, stats: &mut LoopStats) -> Due {
        if now < self.next {
            return Due::Not;
        }
        let late = now - self.next;
        if late > self.period {
            let skipped = (late.as_nanos() / self.period.as_nanos()) as u64;
            stats.overruns += 1;
            stats.skipped_ticks += skipped;
            self.next += self.period * (skipped as u32);
        }
        self.next += self.period;
        if clock_ready {
            Due::Tick
        } else {
            let first = !self.warned_not_ready;
            self.warned_not_ready = true;
            Due::WaitingForClock { first }
        }
    }
}

/// What one drain of the subscriptions saw that the lockstep decision needs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Arrivals {
    /// The stamp last answered when the drain began.
    answered: Option<Time>,
    /// Newest stamp of a sensor message the controller rejected.
    pub rejected: Option<Time>,
    /// A JointState came again with the stamp last answered.
    pub resent: Option<Time>,
}

impl Arrivals {
    /// A drain after the tick that answered `answered` (`None`: no re-sends to look for).
    pub fn since(answered: Option<Time>) -> Arrivals {
        Arrivals {
            answered,
            ..Arrivals::default()
        }
    }

    /// A JointState stamped `stamp`: a re-send when that stamp was the last answered (the
    /// peer sends a tick's sensors again when no answer came back).
    pub fn note_joint_state(&mut self, stamp: Time) {
        if self.answered == Some(stamp) {
            self.resent = self.answered;
        }
    }

    /// A sensor message stamped `stamp` that the controller rejected.
    pub fn note_rejected(&mut self, stamp: Time) {
        self.rejected = self.rejected.max(Some(stamp));
    }
}

/// The controller's side of a lockstep decision.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SensorState {
    /// Stamp of the newest valid joint sample.
    pub joint_stamp: Option<Time>,
    /// Stamp of the newest valid IMU sample.
    pub imu_stamp: Option<Time>,
    /// STANDING or WALKING (a fault would change the mode).
    pub active: bool,
}

impl SensorState {
    pub fn of(ctl: &Controller) -> SensorState {
        SensorState {
            joint_stamp: ctl.joint_stamp(),
            imu_stamp: ctl.imu_stamp(),
            active: matches!(ctl.mode(), Mode::Standing | Mode::Walking),
        }
    }
}

/// What the lockstep loop does after a drain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Tick at controller time `now`; the answer carries `stamp`.
    Tick { now: f64, stamp: Time },
    /// Publish the answer to `stamp` again, without ticking (that would break determinism).
    Repeat { stamp: Time },
    /// Nothing to answer yet.
    Wait,
}

/// The lockstep rules.
#[derive(Debug, Clone)]
pub struct Lockstep {
    /// One stream ahead of the other by more than this (s) is answered as stale.
    stale_after_s: f64,
    answered: Option<Time>,
}

impl Lockstep {
    pub fn new(stale_after_s: f64) -> Lockstep {
        Lockstep {
            stale_after_s,
            answered: None,
        }
    }

    /// The stamp of the last tick.
    pub fn answered(&self) -> Option<Time> {
        self.answered
    }

    /// Decide after a drain; a `Tick` is taken as done (its stamp is then the one answered).
    pub fn decide(&mut self, s: SensorState, seen: Arrivals) -> Decision {
        let last = self.answered;
        let tick = match (s.joint_stamp, s.imu_stamp) {
            // invalid input while active: answer at once (the tick goes to DAMPING)
            _ if s.active && seen.rejected.is_some() && last < seen.rejected => seen.rejected,
            // a matched pair for a stamp not yet answered
            (Some(a), Some(b)) if a == b && last != Some(a) => Some(a),
            // one stream ran ahead beyond the timeout: tick so staleness is detected
            (Some(a), Some(b))
                if last != Some(a.max(b))
                    && (a.as_secs_f64() - b.as_secs_f64()).abs() > self.stale_after_s =>
            {
                Some(a.max(b))
            }
            _ => None,
        };
        match (tick, seen.resent) {
            (Some(stamp), _) => {
                self.answered = Some(stamp);
                Decision::Tick {
                    now: stamp.as_secs_f64(),
                    stamp,
                }
            }
            (None, Some(stamp)) => Decision::Repeat { stamp },
            (None, None) => Decision::Wait,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: Duration = Duration::from_millis(20);

    #[test]
    fn deadlines_are_absolute_and_skip_what_was_missed() {
        let t0 = Instant::now();
        let mut d = Deadlines::new(P, t0);
        let mut s = LoopStats::default();
        assert_eq!(
            d.due(t0 + Duration::from_millis(19), true, &mut s),
            Due::Not
        );
        assert_eq!(d.wait_timeout(t0), P - EARLY_WAKE);
        assert_eq!(
            d.wait_timeout(t0 + Duration::from_millis(19)),
            Duration::ZERO
        );
        assert_eq!(d.rest(t0), None, "too far for a precise sleep");
        assert_eq!(
            d.rest(t0 + Duration::from_millis(19)),
            Some(Duration::from_millis(1))
        );
        assert_eq!(d.rest(t0 + P), None, "already due");
        // on time, or late by up to a period: no overrun, the next deadline is absolute
        assert_eq!(
            d.due(t0 + Duration::from_millis(21), true, &mut s),
            Due::Tick
        );
        assert_eq!(d.next(), t0 + 2 * P);
        assert_eq!(
            d.due(t0 + Duration::from_millis(60), true, &mut s),
            Due::Tick
        );
        assert_eq!(d.next(), t0 + 3 * P);
        assert_eq!((s.overruns, s.skipped_ticks), (0, 0));
        // 65 ms late at the 60 ms deadline: an overrun, 3 deadlines skipped, next at 140 ms
        assert_eq!(
            d.due(t0 + Duration::from_millis(125), true, &mut s),
            Due::Tick
        );
        assert_eq!((s.overruns, s.skipped_ticks), (1, 3));
        assert_eq!(d.next(), t0 + 7 * P);
    }

    #[test]
    fn deadlines_wait_for_the_clock_and_say_so_once() {
        let t0 = Instant::now();
        let mut d = Deadlines::new(P, t0);
        let mut s = LoopStats::default();
        assert_eq!(
            d.due(t0 + P, false, &mut s),
            Due::WaitingForClock { first: true }
        );
        assert_eq!(
            d.due(t0 + 2 * P, false, &mut s),
            Due::WaitingForClock { first: false }
        );
        assert_eq!(d.due(t0 + 3 * P, true, &mut s), Due::Tick);
    }

    fn t(ms: i64) -> Time {
        Time::from_nanos(ms * 1_000_000)
    }

    fn sensors(js: Option<i64>, imu: Option<i64>, active: bool) -> SensorState {
        SensorState {
            joint_stamp: js.map(t),
            imu_stamp: imu.map(t),
            active,
        }
    }

    fn tick(ms: i64) -> Decision {
        Decision::Tick {
            now: t(ms).as_secs_f64(),
            stamp: t(ms),
        }
    }

    #[test]
    fn one_tick_per_matched_stamp() {
        let mut l = Lockstep::new(0.1);
        let none = Arrivals::default();
        assert_eq!(l.decide(sensors(None, None, false), none), Decision::Wait);
        assert_eq!(
            l.decide(sensors(Some(20), None, false), none),
            Decision::Wait
        );
        assert_eq!(
            l.decide(sensors(Some(20), Some(0), false), none),
            Decision::Wait,
            "within the timeout: wait for the pair"
        );
        assert_eq!(l.decide(sensors(Some(20), Some(20), false), none), tick(20));
        assert_eq!(l.answered(), Some(t(20)));
        assert_eq!(
            l.decide(sensors(Some(20), Some(20), true), none),
            Decision::Wait,
            "answered once"
        );
        assert_eq!(l.decide(sensors(Some(40), Some(40), true), none), tick(40));
    }

    #[test]
    fn a_stream_that_runs_ahead_is_answered_as_stale() {
        let mut l = Lockstep::new(0.1);
        let none = Arrivals::default();
        assert_eq!(l.decide(sensors(Some(20), Some(20), true), none), tick(20));
        // the IMU stopped at 20 ms; joints run on
        assert_eq!(
            l.decide(sensors(Some(120), Some(20), true), none),
            Decision::Wait
        );
        assert_eq!(
            l.decide(sensors(Some(140), Some(20), true), none),
            tick(140)
        );
        assert_eq!(
            l.decide(sensors(Some(140), Some(20), true), none),
            Decision::Wait
        );
        // either stream
        assert_eq!(
            l.decide(sensors(Some(140), Some(260), true), none),
            tick(260)
        );
    }

    #[test]
    fn a_rejected_input_while_active_is_answered_at_once() {
        let mut l = Lockstep::new(0.1);
        let none = Arrivals::default();
        assert_eq!(l.decide(sensors(Some(20), Some(20), true), none), tick(20));
        let mut bad = Arrivals::default();
        bad.note_rejected(t(40));
        bad.note_rejected(t(30));
        assert_eq!(bad.rejected, Some(t(40)), "the newest rejected stamp");
        // the joints of 40 ms were rejected (the valid ones are still of 20 ms), the IMU's
        // were not: the rejected stamp is answered, once
        assert_eq!(l.decide(sensors(Some(20), Some(40), true), bad), tick(40));
        assert_eq!(
            l.decide(sensors(Some(20), Some(40), true), bad),
            Decision::Wait,
            "only once"
        );
        // not while inactive (WAITING or DAMPING: nothing to stop)
        let mut l = Lockstep::new(0.1);
        assert_eq!(l.decide(sensors(None, None, false), bad), Decision::Wait);
        // nor for a stamp older than the last answer
        let mut l = Lockstep::new(0.1);
        assert_eq!(l.decide(sensors(Some(60), Some(60), true), none), tick(60));
        assert_eq!(
            l.decide(sensors(Some(60), Some(60), true), bad),
            Decision::Wait
        );
    }

    #[test]
    fn a_resent_tick_is_answered_again_without_a_tick() {
        let mut l = Lockstep::new(0.1);
        let mut seen = Arrivals::since(l.answered());
        seen.note_joint_state(t(20));
        assert_eq!(seen.resent, None, "nothing answered yet");
        assert_eq!(l.decide(sensors(Some(20), Some(20), true), seen), tick(20));
        let mut seen = Arrivals::since(l.answered());
        seen.note_joint_state(t(20));
        assert_eq!(seen.resent, Some(t(20)));
        assert_eq!(
            l.decide(sensors(Some(20), Some(20), true), seen),
            Decision::Repeat { stamp: t(20) }
        );
        // a new tick in the same drain wins over the repeat
        let mut seen = Arrivals::since(l.answered());
        seen.note_joint_state(t(20));
        assert_eq!(l.decide(sensors(Some(40), Some(40), true), seen), tick(40));
        // an older stamp than the last answer is no re-send
        let mut seen = Arrivals::since(l.answered());
        seen.note_joint_state(t(20));
        assert_eq!(seen.resent, None);
    }

    #[test]
    fn histogram_bins_by_exclusive_upper_bounds() {
        let mut h = MicrosHistogram::default();
        for us in [0, 9, 10, 19, 49, 50, 99, 100, 999, 1000, 1_000_000] {
            h.add(Duration::from_micros(us));
        }
        assert_eq!(h.counts, [2, 2, 1, 2, 1, 0, 1, 2]);
        let json = serde_json::to_value(h).unwrap();
        assert_eq!(json["upper_us"][6], 1000);
        assert_eq!(json["counts"][7], 2);
    }
}
