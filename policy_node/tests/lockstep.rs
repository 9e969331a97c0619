//! The node's lockstep loop without DDS: messages through the `Inbox` on the sensor-stamp
//! clock, the `Lockstep` decision, the controller's tick; one test per rule.

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::Quaternion;
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::core::command::CommandParams;
use policy_node::core::contract::Policy;
use policy_node::core::safety::{DampingBehavior, Mode, Reason, SafetyParams};
use policy_node::core::tick::Controller;
use policy_node::runtime::clock::{ControllerClock, Source};
use policy_node::runtime::inbox::Inbox;
use policy_node::runtime::schedule::{Decision, Lockstep, SensorState};
use policy_node::test_support::*;
use std::time::Instant;

const TIMEOUT: f64 = 0.1;

/// A controller, its lockstep clock and decision, and what was answered (as the node publishes
/// it: the stamp and the targets).
struct Loop {
    ctl: Controller,
    clock: ControllerClock,
    lockstep: Lockstep,
    answers: Vec<(Time, Vec<f64>)>,
}

impl Loop {
    fn new() -> Loop {
        let c = synthetic_contract();
        let w = synthetic_weights(&c, 3);
        let params = SafetyParams {
            sensor_timeout_s: TIMEOUT,
            stand_ramp_s: 0.04,
            stand_settle_s: 0.0,
            stand_snap_rad: 0.0,
            auto_walk: true,
            max_tilt_rad: 0.8,
            min_base_height_m: 0.7,
            damping: DampingBehavior::Soften,
        };
        let policy = Policy {
            contract: c,
            weights: w,
        };
        Loop {
            ctl: Controller::new(policy, params, CommandParams::default()),
            clock: ControllerClock::new(Source::SensorStamps, TIMEOUT, Instant::now()),
            lockstep: Lockstep::new(TIMEOUT),
            answers: Vec::new(),
        }
    }

    /// One drain with these messages, then the decision, as the node's lockstep loop does.
    fn drain(&mut self, js: &[JointState], imu: &[Imu]) -> Decision {
        let at = Instant::now();
        let mut inbox = Inbox::new(&mut self.ctl, &mut self.clock, self.lockstep.answered());
        for m in js {
            let _ = inbox.joint_state(m, at);
        }
        for m in imu {
            let _ = inbox.imu(m, at);
        }
        let seen = inbox.seen;
        let d = self.lockstep.decide(SensorState::of(&self.ctl), seen);
        match d {
            Decision::Tick { now, stamp } => {
                self.ctl.tick(now);
                if let Some(t) = self.ctl.targets() {
                    self.answers.push((stamp, t.to_vec()));
                }
            }
            Decision::Repeat { stamp } => {
                let t = self.ctl.targets().expect("a repeat has targets").to_vec();
                self.answers.push((stamp, t));
            }
            Decision::Wait => {}
        }
        d
    }

    /// Good sensors for tick k (20 ms apart).
    fn step(&mut self, k: i64) -> Decision {
        self.drain(&[joints(k)], &[imu(k)])
    }
}

fn stamp(k: i64) -> Time {
    Time::from_nanos(1_000_000_000 + k * 20_000_000)
}

fn joints(k: i64) -> JointState {
    let names = leg_joint_names();
    let n = names.len();
    let mut js = JointState {
        name: names,
        position: vec![0.05; n],
        velocity: vec![0.0; n],
        ..Default::default()
    };
    js.header.stamp = stamp(k);
    js
}

fn imu(k: i64) -> Imu {
    let mut m = Imu {
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
        ..Default::default()
    };
    m.header.stamp = stamp(k);
    m
}

fn tick(k: i64) -> Decision {
    Decision::Tick {
        now: stamp(k).as_secs_f64(),
        stamp: stamp(k),
    }
}

/// Run good ticks from `from` until WALKING; returns the next k.
fn until_walking(l: &mut Loop, from: i64) -> i64 {
    for k in from..from + 50 {
        assert_eq!(l.step(k), tick(k));
        if l.ctl.mode() == Mode::Walking {
            return k + 1;
        }
    }
    panic!("never WALKING");
}

#[test]
fn one_tick_per_stamp_on_the_stamp_clock() {
    let mut l = Loop::new();
    // joints alone: nothing to answer yet
    assert_eq!(l.drain(&[joints(0)], &[]), Decision::Wait);
    assert_eq!(l.drain(&[], &[imu(0)]), tick(0));
    assert_eq!(l.ctl.mode(), Mode::Standing);
    assert_eq!(l.ctl.status(0.0).mode_since_s, stamp(0).as_secs_f64());
    // the same stamp again from the IMU only: no second tick
    assert_eq!(l.drain(&[], &[imu(0)]), Decision::Wait);
    let k = until_walking(&mut l, 1);
    let ticks = l.ctl.counters().ticks;
    assert_eq!(l.step(k), tick(k));
    assert_eq!(l.ctl.counters().ticks, ticks + 1);
    assert_eq!(
        l.answers.last().unwrap().0,
        stamp(k),
        "answers carry the stamp"
    );
}

#[test]
fn a_rejected_input_while_walking_is_answered_at_once_with_damping() {
    let mut l = Loop::new();
    let k = until_walking(&mut l, 0);
    let mut bad = joints(k);
    bad.position[3] = f64::NAN;
    // the IMU of tick k is fine, the joints are not: answer k now, not after a timeout
    assert_eq!(l.drain(&[bad], &[imu(k)]), tick(k));
    assert_eq!(l.ctl.mode(), Mode::Damping);
    assert!(matches!(
        l.ctl.last_transition().unwrap().reason,
        Reason::InvalidInput { .. }
    ));
    let (s, targets) = l.answers.last().unwrap();
    assert_eq!(*s, stamp(k));
    assert!(targets.iter().all(|t| t.is_finite()));
    // answered once
    assert_eq!(l.drain(&[], &[]), Decision::Wait);
}

#[test]
fn a_rejected_input_while_waiting_waits() {
    let mut l = Loop::new();
    let mut bad = joints(0);
    bad.name.pop();
    assert_eq!(l.drain(&[bad], &[imu(0)]), Decision::Wait);
    assert_eq!(l.ctl.mode(), Mode::Waiting);
    assert_eq!(l.ctl.counters().rejected_joint_msgs, 1);
}

#[test]
fn a_stream_that_runs_ahead_is_answered_as_stale() {
    let mut l = Loop::new();
    let k = until_walking(&mut l, 0);
    // the IMU stops; joints run on: within the timeout the node waits for the pair
    let mut j = k;
    while (stamp(j).as_secs_f64() - stamp(k - 1).as_secs_f64()) <= TIMEOUT {
        assert_eq!(l.drain(&[joints(j)], &[]), Decision::Wait, "k {j}");
        j += 1;
    }
    // beyond it, the joints' stamp is answered, and the IMU is stale
    assert_eq!(l.drain(&[joints(j)], &[]), tick(j));
    assert_eq!(l.ctl.mode(), Mode::Damping);
    assert!(matches!(
        l.ctl.last_transition().unwrap().reason,
        Reason::StaleImu { .. }
    ));
}

#[test]
fn a_resent_tick_is_answered_again_unchanged_without_a_tick() {
    let mut l = Loop::new();
    let k = until_walking(&mut l, 0);
    assert_eq!(l.step(k), tick(k));
    let ticks = l.ctl.counters().ticks;
    let first = l.answers.last().unwrap().clone();
    // the peer lost the answer and sends tick k again
    assert_eq!(l.step(k), Decision::Repeat { stamp: stamp(k) });
    assert_eq!(l.ctl.counters().ticks, ticks, "no second tick");
    assert_eq!(*l.answers.last().unwrap(), first, "the same answer");
    // and the run goes on as if nothing happened
    assert_eq!(l.step(k + 1), tick(k + 1));
}

#[test]
fn the_loop_is_deterministic() {
    let run = || {
        let mut l = Loop::new();
        for k in 0..30 {
            l.step(k);
            if k == 12 {
                l.step(k); // a re-send
            }
        }
        l.answers
    };
    let a = run();
    assert_eq!(a.len(), 31);
    assert_eq!(a, run());
}
