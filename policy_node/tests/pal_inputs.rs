//! What a real robot adds to the controller: the emergency stop, the target rate limit and the
//! IMU mount, tick by tick (issue 17).

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::Quaternion;
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::core::command::CommandParams;
use policy_node::core::contract::Policy;
use policy_node::core::imu_mount::ImuMount;
use policy_node::core::safety::{Mode, Operator, Reason, SafetyParams};
use policy_node::core::target_rate::RateLimiter;
use policy_node::core::tick::Controller;
use policy_node::test_support::*;
use std::f64::consts::PI;

const DT: f64 = 0.02;

fn policy() -> Policy {
    synthetic_policy(11)
}

fn params() -> SafetyParams {
    quick_safety_params()
}

fn controller() -> Controller {
    Controller::new(policy(), params(), CommandParams::default())
}

fn stamp(t: f64) -> Time {
    Time::from_nanos((t * 1e9).round() as i64)
}

fn joints(t: f64, pos: &[f64]) -> JointState {
    let mut js = JointState {
        name: leg_joint_names(),
        position: pos.to_vec(),
        velocity: vec![0.0; pos.len()],
        ..Default::default()
    };
    js.header.stamp = stamp(t);
    js
}

/// An IMU reading of an upright base, as an IMU mounted `mount` reports it.
fn imu(t: f64, mount: &ImuMount) -> Imu {
    let base = policy_node::core::imu::ImuSample {
        stamp: stamp(t),
        orientation: [0.0, 0.0, 0.0, 1.0],
        gyro: [0.0, 0.0, 0.3],
    };
    let r = mount.from_base(base);
    let [x, y, z, w] = r.orientation;
    let mut m = Imu {
        orientation: Quaternion { x, y, z, w },
        ..Default::default()
    };
    m.angular_velocity.x = r.gyro[0];
    m.angular_velocity.y = r.gyro[1];
    m.angular_velocity.z = r.gyro[2];
    m.header.stamp = stamp(t);
    m
}

/// Feed one sensor pair at `t` and tick.
fn step(c: &mut Controller, t: f64, pos: &[f64], mount: &ImuMount) -> Mode {
    c.on_joint_state(&joints(t, pos), t).unwrap();
    c.on_imu(&imu(t, mount), t).unwrap();
    c.tick(t).mode
}

fn defaults() -> Vec<f64> {
    synthetic_contract()
        .joints
        .iter()
        .map(|j| j.default)
        .collect()
}

/// Run from WAITING into WALKING; returns the time reached.
fn walk(c: &mut Controller, mount: &ImuMount) -> f64 {
    let d = defaults();
    let mut t = 0.0;
    for _ in 0..200 {
        t += DT;
        if step(c, t, &d, mount) == Mode::Walking {
            return t;
        }
    }
    panic!("never walked: {:?}", c.mode());
}

#[test]
fn estop_damps_at_once_and_latches_until_released_and_reset() {
    let id = ImuMount::IDENTITY;
    let d = defaults();
    let mut c = controller();
    let mut t = walk(&mut c, &id);
    c.on_estop(true);
    t += DT;
    let r = {
        c.on_joint_state(&joints(t, &d), t).unwrap();
        c.on_imu(&imu(t, &id), t).unwrap();
        c.tick(t)
    };
    assert_eq!(r.mode, Mode::Damping, "the next tick damps");
    assert_eq!(r.transitions[0].reason, Reason::EmergencyStop);
    assert!(c.status(t).estop);
    // Engaged: an operator reset is refused, the mode stays DAMPING.
    for _ in 0..5 {
        c.on_operator(Operator::Reset);
        t += DT;
        assert_eq!(step(&mut c, t, &d, &id), Mode::Damping);
    }
    // Released: still latched until the operator resets, like `stop`.
    c.on_estop(false);
    t += DT;
    assert_eq!(step(&mut c, t, &d, &id), Mode::Damping);
    c.on_operator(Operator::Reset);
    t += DT;
    assert_ne!(step(&mut c, t, &d, &id), Mode::Damping);
    // Engaged while WAITING or STANDING: never stands up into a walk.
    let mut c = controller();
    c.on_estop(true);
    assert_eq!(step(&mut c, DT, &d, &id), Mode::Damping);
}

#[test]
fn rate_limit_clips_walking_targets_and_counts() {
    let id = ImuMount::IDENTITY;
    let d = defaults();
    // Without a limit, the first policy targets jump from the default pose.
    let mut free = controller();
    let t = walk(&mut free, &id);
    let jump: f64 = free
        .targets()
        .unwrap()
        .iter()
        .zip(&d)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(jump > 0.01, "the synthetic policy moves ({jump})");
    // 0.1 rad/s · 20 ms: at most 2 mrad a tick.
    let mut c = controller().with_rate_limit(Some(RateLimiter::new(vec![0.1; 12])));
    let t2 = walk(&mut c, &id);
    assert_eq!(t, t2, "the limit does not change when walking starts");
    let mut last = c.targets().unwrap().to_vec();
    for (a, b) in last.iter().zip(&d) {
        assert!((a - b).abs() <= 0.1 * DT + 1e-12, "{a} vs default {b}");
    }
    let mut tt = t2;
    for _ in 0..20 {
        tt += DT;
        assert_eq!(step(&mut c, tt, &d, &id), Mode::Walking);
        let now = c.targets().unwrap().to_vec();
        for (a, b) in now.iter().zip(&last) {
            assert!((a - b).abs() <= 0.1 * DT + 1e-12);
            assert!(a.is_finite());
        }
        last = now;
    }
    let s = c.status(tt);
    let counters = s.target_rate.expect("limit on");
    assert!(counters.clipped_ticks > 0);
    assert_eq!(counters.clipped_joints.len(), 12);
    let json = serde_json::to_value(&s).unwrap();
    assert!(json["target_rate"]["clipped_ticks"].as_u64().unwrap() > 0);
    assert_eq!(json["estop"], false);
    // STANDING's ramp (0.2 s here, from a pose 0.05 rad away) needs 0.25 rad/s on average:
    // the limit slows it, and those clips are counted too.
    let mut c = controller().with_rate_limit(Some(RateLimiter::new(vec![0.1; 12])));
    let off: Vec<f64> = d.iter().map(|v| v + 0.05).collect();
    for i in 1..=6 {
        assert_eq!(step(&mut c, f64::from(i) * DT, &off, &id), Mode::Standing);
    }
    assert!(c.status(6.0 * DT).target_rate.unwrap().clipped_ticks > 0);
    // DAMPING follows the measured pose unlimited.
    c.on_operator(Operator::Stop);
    let far: Vec<f64> = d.iter().map(|v| v + 0.3).collect();
    step(&mut c, 7.0 * DT, &far, &id);
    assert_eq!(c.mode(), Mode::Damping);
    let contract = synthetic_contract();
    for ((a, b), j) in c.targets().unwrap().iter().zip(&far).zip(&contract.joints) {
        assert_eq!(
            *a,
            b.clamp(j.lower, j.upper),
            "soften follows the pose at once"
        );
    }
}

/// A flipped IMU (PAL's imu_link) with the mount set walks exactly as an IMU in base_link:
/// same observations, same targets, tick by tick.
#[test]
fn flipped_imu_with_its_mount_gives_identical_targets() {
    let flipped = ImuMount::from_param(&[PI, 0.0, 0.0]).unwrap();
    let d = defaults();
    let mut plain = controller();
    let mut pal = controller().with_imu_mount(flipped);
    let mut t = 0.0;
    for i in 0..60 {
        t += DT;
        let pos: Vec<f64> = d.iter().map(|v| v + 0.001 * f64::from(i % 7)).collect();
        let a = step(&mut plain, t, &pos, &ImuMount::IDENTITY);
        let b = step(&mut pal, t, &pos, &flipped);
        assert_eq!(a, b);
        assert_eq!(plain.targets(), pal.targets(), "tick {i}");
        let (oa, ob) = (plain.observation(), pal.observation());
        for (x, y) in oa.iter().zip(ob) {
            assert!((x - y).abs() <= 1e-6, "tick {i}: {oa:?} vs {ob:?}");
        }
    }
    assert_eq!(plain.mode(), Mode::Walking);
    // Without the mount, the flipped reading is a fall.
    let mut wrong = controller();
    step(&mut wrong, DT, &d, &flipped);
    assert_eq!(step(&mut wrong, 2.0 * DT, &d, &flipped), Mode::Damping);
}
