//! The controller with the identification's pieces wired in (issue 24): the excitation
//! (`excite`) played during STANDING, and the start-up IMU mount check.

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::Quaternion;
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::core::command::CommandParams;
use policy_node::core::excitation::{self, ExcitationParams, Phase};
use policy_node::core::imu_check::{CheckMode, CheckParams, MountCheck, Soles, Verdict};
use policy_node::core::safety::{Mode, Operator, Reason, Refusal, Request, SafetyParams};
use policy_node::core::tick::{Controller, Note};
use policy_node::runtime::config::NodeConfig;
use policy_node::test_support::*;
use std::path::Path;

const DT: f64 = 0.02;
const MJCF: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../sim_bridge/sim_bridge/model/reemc.xml"
);

fn manual() -> SafetyParams {
    SafetyParams {
        auto_walk: false,
        ..quick_safety_params()
    }
}

fn controller(p: SafetyParams) -> Controller {
    Controller::new(synthetic_policy(11), p, CommandParams::default())
}

fn excitable(p: SafetyParams, duration_s: f64) -> Controller {
    controller(p).with_excitation(ExcitationParams {
        enabled: true,
        duration_s,
        ..ExcitationParams::default()
    })
}

fn stamp(t: f64) -> Time {
    Time::from_nanos((t * 1e9).round() as i64)
}

fn defaults(c: &Controller) -> Vec<f64> {
    c.policy()
        .contract
        .joints
        .iter()
        .map(|j| j.default)
        .collect()
}

/// Joints at the default pose (soles flat), stamped t.
fn joints(c: &Controller, t: f64) -> JointState {
    let contract = &c.policy().contract;
    let mut js = JointState {
        name: contract.joints.iter().map(|j| j.name.clone()).collect(),
        position: defaults(c),
        velocity: vec![0.0; contract.joints.len()],
        ..Default::default()
    };
    js.header.stamp = stamp(t);
    js
}

/// An IMU rolled by `roll` (rad) about its x axis.
fn imu(t: f64, roll: f64) -> Imu {
    let mut m = Imu {
        orientation: Quaternion {
            x: (roll / 2.0).sin(),
            y: 0.0,
            z: 0.0,
            w: (roll / 2.0).cos(),
        },
        ..Default::default()
    };
    m.header.stamp = stamp(t);
    m
}

fn step_roll(c: &mut Controller, t: f64, roll: f64) -> policy_node::core::tick::TickReport {
    let js = joints(c, t);
    c.on_joint_state(&js, t).unwrap();
    c.on_imu(&imu(t, roll), t).unwrap();
    c.tick(t)
}

fn step(c: &mut Controller, t: f64) -> policy_node::core::tick::TickReport {
    step_roll(c, t, 0.0)
}

/// Tick with fresh sensors from t for `s` seconds; returns the time after.
fn run_for(c: &mut Controller, mut t: f64, s: f64) -> f64 {
    let end = t + s;
    while t < end - 1e-9 {
        step(c, t);
        t += DT;
    }
    t
}

#[test]
fn excite_is_refused_when_off_or_before_standing_settles() {
    let mut c = controller(manual());
    let t = run_for(&mut c, 0.0, 1.0);
    assert_eq!(c.mode(), Mode::Standing);
    c.on_excite();
    step(&mut c, t);
    let s = c.excitation();
    assert_eq!(s.state, Phase::Idle);
    assert!(s.refused.as_deref().unwrap().contains("off"), "{s:?}");
    assert_eq!(c.counters().refused_requests, 1);
    assert!(c
        .take_notes()
        .iter()
        .any(|n| matches!(n, Note::ExcitationRefused(_))));

    // enabled, but during the ramp (0.2 s) + settle (0.1 s)
    let mut c = excitable(manual(), 4.0);
    let t = run_for(&mut c, 0.0, 0.1);
    assert_eq!(c.mode(), Mode::Standing);
    c.on_excite();
    step(&mut c, t);
    assert!(c.excitation().refused.unwrap().contains("has not settled"));
    // and in WAITING
    let mut c = excitable(manual(), 4.0);
    c.on_excite();
    c.tick(0.0);
    assert!(c.excitation().refused.unwrap().contains("STANDING"));
    assert!(excitation::is_request(" Excite\n") && !excitation::is_request("excited"));
}

/// Played: the targets are the default plus the multi-sine, within the joints' limits and the
/// speed bound; a `walk` waits for its end; then back at the default and walking.
#[test]
fn excitation_plays_about_the_default_and_walk_waits_for_its_end() {
    let dur = 4.0;
    let mut c = excitable(manual(), dur);
    let d = defaults(&c);
    let mut t = run_for(&mut c, 0.0, 0.5);
    c.on_excite();
    let r = step(&mut c, t);
    assert_eq!(c.excitation().state, Phase::Running);
    assert_eq!(c.take_notes(), [Note::Excitation(Phase::Running)]);
    assert!(r.has_targets);
    let t0 = t;
    t += DT;
    c.on_operator(Operator::Walk);
    let mut prev = c.targets().unwrap().to_vec();
    let mut peak: f64 = 0.0;
    let amp = ExcitationParams::default().amplitude_rad;
    let max_speed = ExcitationParams::default().max_speed();
    let contract = c.policy().contract.clone();
    while c.excitation().state == Phase::Running {
        let r = step(&mut c, t);
        let targets = c.targets().unwrap();
        if c.excitation().state == Phase::Running {
            assert_eq!(r.mode, Mode::Standing, "walk waits at {t}");
            for (i, (x, dv)) in targets.iter().zip(&d).enumerate() {
                let want = dv + excitation::offset(i, t - t0, amp, dur);
                assert!((x - want).abs() < 1e-12, "joint {i} at {t}: {x} vs {want}");
                let j = &contract.joints[i];
                assert!(*x >= j.lower && *x <= j.upper);
                assert!((x - prev[i]).abs() / DT <= max_speed + 1e-9);
                peak = peak.max((x - dv).abs());
            }
        }
        prev = targets.to_vec();
        t += DT;
        assert!(t < t0 + dur + 1.0);
    }
    assert!(peak > 0.5 * amp && peak <= amp + 1e-12, "{peak}");
    assert_eq!(c.excitation().state, Phase::Done);
    assert_eq!(c.take_notes(), [Note::Excitation(Phase::Done)]);
    // the tick that ended it held the default; the next one walks (the waiting walk)
    assert_eq!(c.mode(), Mode::Standing);
    assert_eq!(c.targets().unwrap(), d.as_slice());
    step(&mut c, t);
    t += DT;
    assert_eq!(c.mode(), Mode::Walking);
    assert_eq!(c.last_transition().unwrap().reason, Reason::OperatorWalk);
    let j = serde_json::to_value(c.status(t)).unwrap();
    assert_eq!(j["excitation"]["state"], "done");
    assert_eq!(j["excitation"]["count"], 1);
    // in WALKING it is refused
    c.on_excite();
    step(&mut c, t);
    assert!(c.excitation().refused.unwrap().contains("STANDING"));
}

#[test]
fn a_stale_sensor_or_the_estop_mid_excitation_damps_and_aborts_it() {
    // stale IMU
    let mut c = excitable(manual(), 4.0);
    let mut t = run_for(&mut c, 0.0, 0.5);
    c.on_excite();
    t = run_for(&mut c, t, 1.0);
    assert_eq!(c.excitation().state, Phase::Running);
    for _ in 0..10 {
        let js = joints(&c, t);
        c.on_joint_state(&js, t).unwrap();
        c.tick(t);
        t += DT;
    }
    assert_eq!(c.mode(), Mode::Damping);
    assert!(matches!(
        c.last_transition().unwrap().reason,
        Reason::StaleImu { .. }
    ));
    assert_eq!(c.excitation().state, Phase::Aborted);
    assert!(c.take_notes().contains(&Note::Excitation(Phase::Aborted)));
    // DAMPING softens: the targets follow the measured pose, no offset added
    assert_eq!(c.targets().unwrap(), defaults(&c).as_slice());

    // e-stop
    let mut c = excitable(manual(), 4.0);
    let mut t = run_for(&mut c, 0.0, 0.5);
    c.on_excite();
    t = run_for(&mut c, t, 1.0);
    c.on_estop(true);
    step(&mut c, t);
    assert_eq!(c.mode(), Mode::Damping);
    assert_eq!(c.excitation().state, Phase::Aborted);
    // a reset and a new STANDING do not restart it by themselves
    c.on_estop(false);
    c.on_operator(Operator::Reset);
    run_for(&mut c, t + DT, 1.0);
    assert_eq!(c.mode(), Mode::Standing);
    assert_eq!(c.excitation().state, Phase::Aborted);
    assert_eq!(c.excitation().count, 1);
}

fn checked(p: SafetyParams, mode: CheckMode) -> Controller {
    let c = controller(p);
    let names: Vec<String> = c
        .policy()
        .contract
        .joint_names()
        .map(String::from)
        .collect();
    let tree = policy_node::core::mjcf::body_tree_of(Path::new(MJCF)).unwrap();
    let check = MountCheck::new(
        CheckParams {
            mode,
            ..CheckParams::default()
        },
        Soles::from_tree(&tree, &names).unwrap(),
    );
    c.with_mount_check(Some(check))
}

/// Tick with an IMU rolled `roll` until `s` seconds passed.
fn run_roll(c: &mut Controller, mut t: f64, s: f64, roll: f64) -> f64 {
    let end = t + s;
    while t < end - 1e-9 {
        step_roll(c, t, roll);
        t += DT;
    }
    t
}

#[test]
fn imu_mount_check_passes_a_right_mount_and_auto_walk_waits_for_it() {
    let mut c = checked(quick_safety_params(), CheckMode::Check);
    let mut walked_at = None;
    let mut t = 0.0;
    while t < 1.5 {
        let r = step_roll(&mut c, t, 0.5f64.to_radians());
        if r.mode == Mode::Walking && walked_at.is_none() {
            walked_at = Some(t);
        }
        t += DT;
    }
    // ramp 0.2 s, then the check's 0.5 s window (longer than the settle time, 0.1 s)
    let w = walked_at.expect("walks");
    assert!((w - 0.7).abs() < 1e-6, "{w}");
    let notes = c.take_notes();
    assert!(
        notes
            .iter()
            .any(|n| matches!(n, Note::MountCheck(Verdict::Pass { error_deg }) if (error_deg - 0.5).abs() < 0.01)),
        "{notes:?}"
    );
    let j = serde_json::to_value(c.status(t)).unwrap();
    assert_eq!(j["imu_mount_check"]["result"]["verdict"], "pass");
}

#[test]
fn imu_mount_check_refuses_walk_for_a_wrong_mount() {
    let mut c = checked(quick_safety_params(), CheckMode::Check);
    let roll = 3f64.to_radians();
    let mut t = run_roll(&mut c, 0.0, 2.0, roll);
    assert_eq!(c.mode(), Mode::Standing, "auto_walk never came");
    let notes = c.take_notes();
    assert!(
        notes
            .iter()
            .any(|n| matches!(n, Note::MountCheck(Verdict::Fail { .. }))),
        "{notes:?}"
    );
    assert!(notes.iter().any(|n| n.to_string().contains("walk refused")));
    let before = c.counters().refused_requests;
    assert_eq!(
        c.on_operator(Operator::Walk),
        Request::Refused(Refusal::ImuMountCheck)
    );
    assert_eq!(c.counters().refused_requests, before + 1);
    t = run_roll(&mut c, t, 1.0, roll);
    assert_eq!(c.mode(), Mode::Standing);
    // stop and reset: a new STANDING checks again, and still refuses
    c.on_operator(Operator::Stop);
    step_roll(&mut c, t, roll);
    c.on_operator(Operator::Reset);
    run_roll(&mut c, t + DT, 2.0, roll);
    assert_eq!(c.mode(), Mode::Standing);
    let j = serde_json::to_value(c.status(t)).unwrap();
    assert_eq!(j["imu_mount_check"]["result"]["verdict"], "fail");
    assert_eq!(j["imu_mount_check"]["checks"], 2);
}

#[test]
fn a_walk_sent_early_waits_for_the_check_and_is_never_used_after_a_failure() {
    let mut c = checked(manual(), CheckMode::Check);
    let roll = 3f64.to_radians();
    step_roll(&mut c, 0.0, roll);
    assert_eq!(c.on_operator(Operator::Walk), Request::Accepted);
    run_roll(&mut c, DT, 3.0, roll);
    assert_eq!(c.mode(), Mode::Standing);
}

#[test]
fn imu_mount_check_apply_corrects_the_mount_and_walks() {
    let mut c = checked(quick_safety_params(), CheckMode::Apply);
    let roll = 3f64.to_radians();
    let t = run_roll(&mut c, 0.0, 1.5, roll);
    assert_eq!(c.mode(), Mode::Walking);
    let (r, p, _) = c.imu_mount().rotation().euler_angles();
    assert!((r - roll).abs() < 1e-6 && p.abs() < 1e-6, "{r} {p}");
    // the policy sees a level base from its first tick: projected gravity (obs[1..4])
    let mut c2 = checked(quick_safety_params(), CheckMode::Apply);
    let mut t2 = 0.0;
    while step_roll(&mut c2, t2, roll).mode != Mode::Walking {
        t2 += DT;
    }
    let g = &c2.observation()[1..4];
    assert!(g[0].abs() < 1e-5 && g[1].abs() < 1e-5, "first tick: {g:?}");
    step_roll(&mut c, t, roll);
    let g = &c.observation()[1..4];
    assert!(g[0].abs() < 1e-5 && g[1].abs() < 1e-5, "{g:?}");
}

#[test]
fn node_config_builds_the_check_and_excitation() {
    let mut cfg = NodeConfig::default();
    assert_eq!(cfg.imu.imu_mount_check, CheckMode::Check, "on by default");
    assert!(!cfg.excitation.excitation_enabled, "off by default");
    let names = leg_joint_names();
    assert!(cfg.mount_check(Path::new(MJCF), &names).unwrap().is_some());
    let e = cfg
        .mount_check(Path::new("/nonexistent.xml"), &names)
        .unwrap_err();
    assert!(e.to_string().contains("nonexistent"), "{e}");
    cfg.apply_override("imu_mount_check=off").unwrap();
    assert!(cfg.mount_check(Path::new(MJCF), &names).unwrap().is_none());
    assert!(cfg.apply_override("imu_mount_check=sometimes").is_err());
    cfg.policy_dir = "weights/x".into();
    cfg.validate().unwrap();
    cfg.apply_override("excitation_amplitude_rad=0.05").unwrap();
    let e = cfg.validate().unwrap_err().to_string();
    assert!(e.contains("amplitude"), "{e}");
    cfg.apply_override("excitation_amplitude_rad=0.02").unwrap();
    cfg.apply_override("imu_mount_check_limit_deg=0").unwrap();
    assert!(cfg.validate().unwrap_err().to_string().contains("limit"));
}

/// With the target rate limit on (the PAL profile's URDF velocity limits) the excitation plays
/// unclipped: its speed bound is a third of the lowest limit.
#[test]
fn excitation_passes_the_target_rate_limit_unclipped() {
    use policy_node::core::target_rate::{
        limits_for, profile_limits, RateLimiter, DEFAULT_PROFILE,
    };
    let names = leg_joint_names();
    let profile = profile_limits(DEFAULT_PROFILE).unwrap();
    let limits = limits_for(&names, &[], &profile).unwrap();
    let dur = 4.0;
    let mut c = excitable(manual(), dur).with_rate_limit(Some(RateLimiter::new(limits)));
    let d = defaults(&c);
    let mut t = run_for(&mut c, 0.0, 0.5);
    c.on_excite();
    let t0 = t;
    let amp = ExcitationParams::default().amplitude_rad;
    while t < t0 + dur + 0.5 {
        step(&mut c, t);
        if c.excitation().state == Phase::Running {
            for (i, x) in c.targets().unwrap().iter().enumerate() {
                let want = d[i] + excitation::offset(i, t - t0, amp, dur);
                assert!((x - want).abs() < 1e-12, "joint {i} at {t}");
            }
        }
        t += DT;
    }
    assert_eq!(c.excitation().state, Phase::Done);
    let j = serde_json::to_value(c.status(t)).unwrap();
    assert_eq!(j["target_rate"]["clipped_ticks"], 0, "{}", j["target_rate"]);
}
