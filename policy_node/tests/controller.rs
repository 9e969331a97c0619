//! The safety state machine and the tick, transition by transition.

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::Quaternion;
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::core::command::CommandParams;
use policy_node::core::contract::Policy;
use policy_node::core::mlp::Mlp;
use policy_node::core::observation::{JointMapper, ObservationBuilder, ObservationInputs};
use policy_node::core::safety::{
    action_to_targets, DampingBehavior, Mode, Operator, Reason, SafetyParams,
};
use policy_node::core::tick::Controller;
use policy_node::test_support::*;

const DT: f64 = 0.02;

fn policy() -> Policy {
    synthetic_policy(11)
}

fn params() -> SafetyParams {
    quick_safety_params()
}

fn controller(p: SafetyParams) -> Controller {
    Controller::new(policy(), p, CommandParams::default())
}

fn stamp(t: f64) -> Time {
    Time::from_nanos((t * 1e9).round() as i64)
}

/// A JointState with the leg joints in reverse order plus an extra joint.
fn joints(t: f64, pos: f64) -> JointState {
    let mut name: Vec<String> = leg_joint_names().into_iter().rev().collect();
    name.push("torso_1_joint".into());
    let n = name.len();
    let mut js = JointState {
        name,
        position: vec![pos; n],
        velocity: (0..n).map(|i| 0.01 * i as f64).collect(),
        effort: vec![],
        ..Default::default()
    };
    js.header.stamp = stamp(t);
    js
}

fn imu(t: f64, pitch: f64) -> Imu {
    let mut m = Imu {
        orientation: Quaternion {
            x: 0.0,
            y: (pitch / 2.0).sin(),
            z: 0.0,
            w: (pitch / 2.0).cos(),
        },
        ..Default::default()
    };
    m.angular_velocity.z = 0.1;
    m.header.stamp = stamp(t);
    m
}

/// Feed fresh sensors and tick at t.
fn step(c: &mut Controller, t: f64) -> policy_node::core::tick::TickReport {
    c.on_joint_state(&joints(t, 0.05), t).unwrap();
    c.on_imu(&imu(t, 0.0), t).unwrap();
    c.tick(t)
}

/// Run from t0 until the mode is `m` (at most n ticks); returns the time.
fn run_until(c: &mut Controller, mut t: f64, m: Mode, n: usize) -> f64 {
    for _ in 0..n {
        let r = step(c, t);
        t += DT;
        if r.mode == m {
            return t;
        }
    }
    panic!("never reached {m}, at {}", c.mode());
}

fn assert_targets_safe(c: &Controller) {
    let contract = &c.policy().contract;
    if let Some(t) = c.targets() {
        for (v, j) in t.iter().zip(&contract.joints) {
            assert!(
                v.is_finite() && *v >= j.lower && *v <= j.upper,
                "{} target {v}",
                j.name
            );
        }
    }
}

#[test]
fn waiting_until_both_sensors_fresh() {
    let mut c = controller(params());
    let r = c.tick(0.0);
    assert_eq!(r.mode, Mode::Waiting);
    assert!(!r.has_targets && c.targets().is_none());
    c.on_joint_state(&joints(0.0, 0.0), 0.0).unwrap();
    assert_eq!(c.tick(0.01).mode, Mode::Waiting, "no IMU yet");
    c.on_imu(&imu(0.02, 0.0), 0.02).unwrap();
    assert_eq!(c.tick(0.2).mode, Mode::Waiting, "both stale by now");
    c.on_joint_state(&joints(0.21, 0.0), 0.21).unwrap();
    c.on_imu(&imu(0.21, 0.0), 0.21).unwrap();
    let r = c.tick(0.22);
    assert_eq!(r.mode, Mode::Standing);
    assert_eq!(r.transitions.len(), 1);
    assert_eq!(r.transitions[0].from, Mode::Waiting);
    assert_eq!(r.transitions[0].reason, Reason::SensorsReady);
    assert!(r.has_targets);
}

#[test]
fn standing_ramps_from_measured_pose_to_default() {
    let mut c = controller(params());
    c.on_joint_state(&joints(0.0, 0.05), 0.0).unwrap();
    c.on_imu(&imu(0.0, 0.0), 0.0).unwrap();
    c.tick(0.0);
    assert_eq!(c.mode(), Mode::Standing);
    let defaults: Vec<f64> = c
        .policy()
        .contract
        .joints
        .iter()
        .map(|j| j.default)
        .collect();
    // first target = measured pose (clamped into limits)
    let first = c.targets().unwrap().to_vec();
    for (i, (t, j)) in first.iter().zip(&c.policy().contract.joints).enumerate() {
        assert!(
            (t - 0.05f64.clamp(j.lower, j.upper)).abs() < 1e-12,
            "joint {i}: {t}"
        );
    }
    // halfway: halfway (smoothstep(0.5) = 0.5)
    step(&mut c, 0.1);
    for (i, t) in c.targets().unwrap().iter().enumerate() {
        let j = &c.policy().contract.joints[i];
        let want = (0.05 + (defaults[i] - 0.05) * 0.5).clamp(j.lower, j.upper);
        assert!((t - want).abs() < 1e-9, "joint {i}: {t} vs {want}");
    }
    // end of ramp: default pose exactly, still STANDING during the settle time
    step(&mut c, 0.2);
    assert_eq!(c.mode(), Mode::Standing);
    assert_eq!(c.targets().unwrap(), defaults.as_slice());
}

/// Joints at the contract's default pose plus `off`, stamped t.
fn at_default(c: &Controller, t: f64, off: f64) -> JointState {
    let contract = &c.policy().contract;
    let mut js = JointState {
        name: contract.joints.iter().map(|j| j.name.clone()).collect(),
        position: contract.joints.iter().map(|j| j.default + off).collect(),
        velocity: vec![0.0; contract.joints.len()],
        ..Default::default()
    };
    js.header.stamp = stamp(t);
    js
}

#[test]
fn standing_at_the_default_pose_skips_the_ramp() {
    let snap = SafetyParams {
        stand_snap_rad: 0.02,
        ..params()
    };
    let defaults: Vec<f64> = policy().contract.joints.iter().map(|j| j.default).collect();
    // a noisy sample 0.015 rad off the default: the targets are the default from the first
    // tick, and walking starts after the settle time alone (0.1 s), not ramp + settle (0.3 s)
    let mut c = controller(snap);
    let mut t = 0.0;
    let mut walking_at = None;
    while t < 0.5 {
        let js = at_default(&c, t, 0.015);
        c.on_joint_state(&js, t).unwrap();
        c.on_imu(&imu(t, 0.0), t).unwrap();
        let r = c.tick(t);
        if r.mode == Mode::Standing {
            assert_eq!(c.targets().unwrap(), defaults.as_slice(), "at {t}");
        }
        if r.mode == Mode::Walking && walking_at.is_none() {
            walking_at = Some(t);
        }
        t += DT;
    }
    assert!((walking_at.unwrap() - 0.1).abs() < 1e-9, "{walking_at:?}");
    // 0.03 rad off is beyond the snap: the ramp starts from the measured pose
    let mut c = controller(snap);
    let js = at_default(&c, 0.0, 0.03);
    c.on_joint_state(&js, 0.0).unwrap();
    c.on_imu(&imu(0.0, 0.0), 0.0).unwrap();
    c.tick(0.0);
    let first = c.targets().unwrap();
    for ((v, d), j) in first.iter().zip(&defaults).zip(&policy().contract.joints) {
        assert!((v - (d + 0.03).clamp(j.lower, j.upper)).abs() < 1e-12);
    }
}

/// When walking starts (auto_walk) if the robot reports `sample(k, js)` at tick k.
fn walking_start(p: SafetyParams, sample: impl Fn(u32, &mut JointState)) -> (f64, Controller) {
    let mut c = controller(p);
    let mut t = 0.0;
    for k in 0..40 {
        let mut js = at_default(&c, t, 0.0);
        sample(k, &mut js);
        c.on_joint_state(&js, t).unwrap();
        c.on_imu(&imu(t, 0.0), t).unwrap();
        if c.tick(t).mode == Mode::Walking {
            return (t, c);
        }
        t += DT;
    }
    panic!("never walked");
}

#[test]
fn one_noisy_first_sample_does_not_force_the_ramp() {
    use policy_node::core::tick::SNAP_SAMPLES;
    let snap = SafetyParams {
        stand_snap_rad: 0.02,
        ..params()
    };
    // the first sample has one joint 0.03 off (noise), the rest are at the default: the mean
    // of the first two is 0.015 off, so STANDING snaps at its second tick and walks after
    // the settle (0.1 s), not after ramp + settle (0.3 s)
    let (at, c) = walking_start(snap, |k, js| {
        if k == 0 {
            js.position[3] += 0.03;
        }
    });
    assert!((at - 0.1).abs() < 1e-9, "walked at {at}");
    drop(c);
    // a pose truly 0.03 off stays off: the ramp, then the settle
    let (at, _) = walking_start(snap, |_, js| js.position[3] += 0.03);
    assert!((at - 0.3).abs() < 1e-9, "walked at {at}");
    // decided only over the first SNAP_SAMPLES samples: at the default only after them, the
    // ramp goes on
    let n = SNAP_SAMPLES;
    let (at, _) = walking_start(snap, |k, js| {
        if k < n {
            js.position[3] += 0.03;
        }
    });
    assert!((at - 0.3).abs() < 1e-9, "walked at {at}");
    // never with stand_snap_rad 0 (the PAL profile: always ramp)
    let always = SafetyParams {
        stand_snap_rad: 0.0,
        ..params()
    };
    let (at, _) = walking_start(always, |k, js| {
        if k == 0 {
            js.position[3] += 0.03;
        }
    });
    assert!((at - 0.3).abs() < 1e-9, "walked at {at}");
}

#[test]
fn walking_starts_at_k0_with_zero_last_action_and_matches_the_library() {
    let mut c = controller(params());
    let t = run_until(&mut c, 0.0, Mode::Walking, 100);
    let t_walk = t - DT;
    assert_eq!(c.last_transition().unwrap().reason, Reason::StandComplete);
    assert!(
        (c.last_transition().unwrap().at - 0.3).abs() < 1e-6,
        "ramp 0.2 + settle 0.1"
    );
    // The first policy tick: rebuild the same observation by hand, from the library pieces.
    let p = policy();
    let mut mapper = JointMapper::new(&p.contract);
    let js = mapper.convert(&joints(t_walk, 0.05)).unwrap();
    let im = policy_node::core::observation::imu_sample(&imu(t_walk, 0.0)).unwrap();
    let zero = vec![0.0f32; 12];
    let mut obs = vec![0.0f32; 45];
    ObservationBuilder::new(&p.contract).build(
        &ObservationInputs {
            joints: &js,
            imu: &im,
            command: [0.0; 3],
            last_action: &zero,
            clock: [0.0, 1.0],
        },
        &mut obs,
    );
    assert_eq!(
        c.observation(),
        obs.as_slice(),
        "k = 0: clock (0, 1), last action 0, zero command"
    );
    let mut a = vec![0.0f32; 12];
    Mlp::new(&p.weights).act(&obs, &mut a);
    assert_eq!(c.action(), a.as_slice());
    let a64: Vec<f64> = a.iter().map(|x| f64::from(*x)).collect();
    assert_eq!(
        c.targets().unwrap(),
        action_to_targets(&p.contract, &a64).as_slice()
    );

    // Next tick: k = 1, last_action = previous action.
    let r = step(&mut c, t);
    assert_eq!(r.k, Some(1));
    assert!(r.policy_ran);
    assert_eq!(&c.observation()[31..43], a.as_slice());
    let phi = 1.0 * DT / 1.0;
    assert!((c.observation()[43] - (std::f64::consts::TAU * phi).sin() as f32).abs() < 1e-6);
    assert_targets_safe(&c);
}

#[test]
fn operator_walk_needed_without_auto_walk() {
    let mut c = controller(SafetyParams {
        auto_walk: false,
        ..params()
    });
    let mut t = 0.0;
    for _ in 0..50 {
        step(&mut c, t);
        t += DT;
    }
    assert_eq!(c.mode(), Mode::Standing);
    c.on_operator(Operator::Walk);
    let r = step(&mut c, t);
    assert_eq!(r.mode, Mode::Walking);
    assert_eq!(r.transitions[0].reason, Reason::OperatorWalk);
    assert_eq!(r.k, Some(0));
}

#[test]
fn operator_stop_and_reset() {
    let mut c = controller(params());
    let mut t = run_until(&mut c, 0.0, Mode::Walking, 100);
    c.on_operator(Operator::Stop);
    let r = step(&mut c, t);
    t += DT;
    assert_eq!(r.mode, Mode::Damping);
    assert_eq!(r.transitions[0].reason, Reason::OperatorStop);
    // DAMPING latches: healthy sensors do not bring it back
    for _ in 0..20 {
        assert_eq!(step(&mut c, t).mode, Mode::Damping);
        t += DT;
    }
    // soften: targets follow the measured pose (clamped)
    for (v, j) in c.targets().unwrap().iter().zip(&c.policy().contract.joints) {
        assert_eq!(*v, 0.05f64.clamp(j.lower, j.upper));
    }
    c.on_operator(Operator::Reset);
    let r = step(&mut c, t);
    assert_eq!(
        r.transitions.iter().map(|x| x.to).collect::<Vec<_>>(),
        vec![Mode::Waiting, Mode::Standing]
    );
    assert_eq!(r.transitions[0].reason, Reason::OperatorReset);
    // auto_walk acted on the first start-up only: after the stop and the reset the robot
    // stands and waits (issue 34: a reset never starts motion by itself)
    let mut t = t + DT;
    for _ in 0..100 {
        assert_eq!(step(&mut c, t).mode, Mode::Standing);
        t += DT;
    }
    // an operator walk walks again, from k = 0
    c.on_operator(Operator::Walk);
    let t = run_until(&mut c, t, Mode::Walking, 100);
    let _ = t;
    assert_eq!(c.status(0.0).k, Some(1));
}

#[test]
fn stale_joints_and_stale_imu_damp() {
    for stale_imu in [false, true] {
        let mut c = controller(params());
        let mut t = run_until(&mut c, 0.0, Mode::Walking, 100);
        let mut before = c.targets().unwrap().to_vec();
        // only one of the two streams continues
        for _ in 0..10 {
            if c.mode() == Mode::Walking {
                before = c.targets().unwrap().to_vec();
            }
            if stale_imu {
                c.on_joint_state(&joints(t, 0.05), t).unwrap();
            } else {
                c.on_imu(&imu(t, 0.0), t).unwrap();
            }
            c.tick(t);
            t += DT;
            if c.mode() == Mode::Damping {
                break;
            }
        }
        assert_eq!(c.mode(), Mode::Damping);
        let reason = &c.last_transition().unwrap().reason;
        if stale_imu {
            assert!(
                matches!(reason, Reason::StaleImu { age_s } if *age_s > 0.1),
                "{reason:?}"
            );
            // joints still fresh → soften: follow the measured pose
            assert_ne!(c.targets().unwrap(), before.as_slice());
        } else {
            assert!(matches!(reason, Reason::StaleJoints { .. }), "{reason:?}");
            // joint data stale → hold the last targets
            assert_eq!(c.targets().unwrap(), before.as_slice());
        }
        assert_targets_safe(&c);
    }
}

#[test]
fn non_finite_input_damps_and_never_reaches_targets() {
    let mut c = controller(params());
    let t = run_until(&mut c, 0.0, Mode::Walking, 100);
    let before = c.targets().unwrap().to_vec();
    let mut js = joints(t, 0.05);
    js.position[3] = f64::NAN;
    assert!(c.on_joint_state(&js, t).is_err());
    c.on_imu(&imu(t, 0.0), t).unwrap();
    let r = c.tick(t);
    assert_eq!(r.mode, Mode::Damping);
    assert!(
        matches!(&r.transitions[0].reason, Reason::InvalidInput { detail } if detail.contains("not finite"))
    );
    assert_eq!(
        c.targets().unwrap(),
        before.as_slice(),
        "holds: joint data invalid"
    );
    assert_eq!(c.counters().rejected_joint_msgs, 1);
    assert_targets_safe(&c);

    // NaN IMU
    let mut c = controller(params());
    let t = run_until(&mut c, 0.0, Mode::Walking, 100);
    c.on_joint_state(&joints(t, 0.05), t).unwrap();
    let mut m = imu(t, 0.0);
    m.angular_velocity.z = f64::INFINITY;
    assert!(c.on_imu(&m, t).is_err());
    assert_eq!(c.tick(t).mode, Mode::Damping);
    assert_targets_safe(&c);
}

#[test]
fn invalid_joint_messages_keep_waiting() {
    let mut c = controller(params());
    let mut js = joints(0.0, 0.0);
    js.name.retain(|n| n != "leg_right_4_joint");
    js.position.truncate(js.name.len());
    js.velocity.truncate(js.name.len());
    let e = c.on_joint_state(&js, 0.0).unwrap_err();
    assert!(e.to_string().contains("leg_right_4_joint"));
    c.on_imu(&imu(0.0, 0.0), 0.0).unwrap();
    let r = c.tick(0.0);
    assert_eq!(r.mode, Mode::Waiting);
    assert!(c
        .status(0.0)
        .joint_error
        .unwrap()
        .contains("leg_right_4_joint"));
    // wrong array lengths
    let mut js = joints(0.0, 0.0);
    js.velocity.pop();
    assert!(c.on_joint_state(&js, 0.0).is_err());
    assert_eq!(c.tick(0.0).mode, Mode::Waiting);
    // a good message recovers
    c.on_joint_state(&joints(0.0, 0.0), 0.0).unwrap();
    assert_eq!(c.tick(0.0).mode, Mode::Standing);
}

#[test]
fn fall_by_tilt_and_by_base_height() {
    let mut c = controller(params());
    let t = run_until(&mut c, 0.0, Mode::Walking, 100);
    c.on_joint_state(&joints(t, 0.05), t).unwrap();
    c.on_imu(&imu(t, 0.9), t).unwrap();
    let r = c.tick(t);
    assert_eq!(r.mode, Mode::Damping);
    assert!(
        matches!(r.transitions[0].reason, Reason::Fall { tilt_rad, .. } if (tilt_rad - 0.9).abs() < 1e-9)
    );

    // tilt below the threshold is fine
    let mut c = controller(params());
    let mut t = run_until(&mut c, 0.0, Mode::Walking, 100);
    for _ in 0..5 {
        c.on_joint_state(&joints(t, 0.05), t).unwrap();
        c.on_imu(&imu(t, 0.7), t).unwrap();
        assert_eq!(c.tick(t).mode, Mode::Walking);
        t += DT;
    }
    c.on_base_height(0.85, t);
    assert_eq!(step(&mut c, t).mode, Mode::Walking);
    c.on_base_height(f64::NAN, t); // ignored
    c.on_base_height(0.6, t + DT);
    let r = step(&mut c, t + DT);
    assert_eq!(r.mode, Mode::Damping);
    assert!(
        matches!(r.transitions[0].reason, Reason::BaseTooLow { height_m, .. } if height_m == 0.6)
    );

    // a robot lying down is not stood up
    let mut c = controller(params());
    c.on_joint_state(&joints(0.0, 0.05), 0.0).unwrap();
    c.on_imu(&imu(0.0, 1.5), 0.0).unwrap();
    let r = c.tick(0.0);
    assert_eq!(r.transitions.last().unwrap().to, Mode::Damping);
}

#[test]
fn hold_damping_holds() {
    let mut c = controller(SafetyParams {
        damping: DampingBehavior::Hold,
        ..params()
    });
    let mut t = run_until(&mut c, 0.0, Mode::Walking, 100);
    c.on_operator(Operator::Stop);
    step(&mut c, t);
    let held = c.targets().unwrap().to_vec();
    for _ in 0..5 {
        t += DT;
        c.on_joint_state(&joints(t, -0.1), t).unwrap();
        c.on_imu(&imu(t, 0.0), t).unwrap();
        c.tick(t);
        assert_eq!(c.targets().unwrap(), held.as_slice());
    }
}

#[test]
fn commands_clamped_rate_limited_and_zeroed_when_stale() {
    let mut c = controller(params());
    let mut t = run_until(&mut c, 0.0, Mode::Walking, 100);
    let scale = c.policy().contract.commands.scale;
    let mut last = [0.0; 3];
    for _ in 0..100 {
        c.on_command([5.0, -5.0, 5.0], t).unwrap();
        step(&mut c, t);
        t += DT;
        let cmd = c.command();
        for i in 0..3 {
            assert!(
                (cmd[i] - last[i]).abs() <= [1.0, 1.0, 2.0][i] * DT + 1e-12,
                "rate limit"
            );
        }
        last = cmd;
        // observation carries the scaled command
        for i in 0..3 {
            assert!((c.observation()[4 + i] - (scale[i] * cmd[i]) as f32).abs() < 1e-6);
        }
    }
    assert_eq!(
        c.command(),
        [1.0, -0.3, 0.5],
        "clamped to the contract's ranges"
    );
    assert!(c.on_command([f64::NAN, 0.0, 0.0], t).is_err());
    assert_eq!(c.counters().rejected_cmd_msgs, 1);
    // stop sending: after the timeout it decays to zero
    for _ in 0..200 {
        step(&mut c, t);
        t += DT;
    }
    assert_eq!(c.command(), [0.0; 3]);
    assert!(c.status(t).command_stale);
    assert_eq!(c.mode(), Mode::Walking);
}

#[test]
fn flood_of_messages_is_harmless() {
    let mut c = controller(params());
    let mut t = run_until(&mut c, 0.0, Mode::Walking, 100);
    for i in 0..20_000 {
        let ti = t + i as f64 * 1e-7;
        c.on_joint_state(&joints(ti, 0.05), ti).unwrap();
        c.on_imu(&imu(ti, 0.0), ti).unwrap();
        let _ = c.on_command([0.3, 0.0, 0.0], ti);
        if i % 7 == 0 {
            let mut bad = joints(ti, 0.05);
            bad.position.push(1.0);
            assert!(c.on_joint_state(&bad, ti).is_err());
            c.on_joint_state(&joints(ti, 0.05), ti).unwrap();
        }
    }
    t += 0.002;
    let r = c.tick(t);
    assert_eq!(r.mode, Mode::Walking);
    assert_eq!(c.counters().ticks as usize, c.counters().ticks as usize);
    assert!(c.counters().joint_msgs > 20_000);
    assert_targets_safe(&c);
}

#[test]
fn targets_always_finite_and_within_limits_under_random_inputs() {
    let mut c = controller(params());
    let mut g = Lcg(5);
    let mut t = 0.0;
    for _ in 0..3000 {
        let js = joints(t, (g.next() * 3.0) as f64);
        let mut js = js;
        for v in js.velocity.iter_mut() {
            *v = (g.next() * 20.0) as f64;
        }
        let _ = c.on_joint_state(&js, t);
        let _ = c.on_imu(&imu(t, (g.next() * 0.5) as f64), t);
        let _ = c.on_command(
            [
                g.next() as f64 * 3.0,
                g.next() as f64,
                g.next() as f64 * 2.0,
            ],
            t,
        );
        if g.next() > 0.995 {
            c.on_operator(Operator::Reset);
        }
        c.tick(t);
        assert_targets_safe(&c);
        t += DT;
    }
}

#[test]
fn non_finite_network_output_is_caught_by_the_target_guard() {
    // Finite but huge weights: inf − inf inside the network gives NaN actions.
    let c = synthetic_contract();
    let mut w = synthetic_weights(&c, 11);
    for (i, k) in w.layers[0].kernel.iter_mut().enumerate() {
        *k = if i % 2 == 0 { 3e38 } else { -3e38 };
    }
    let mut ctl = Controller::new(
        Policy {
            contract: c,
            weights: w,
        },
        params(),
        CommandParams::default(),
    );
    let mut t = 0.0;
    let mut before = None;
    for _ in 0..100 {
        let r = step(&mut ctl, t);
        t += DT;
        if r.mode == Mode::Standing {
            before = ctl.targets().map(|x| x.to_vec());
        }
        if r.mode == Mode::Damping {
            assert!(
                ctl.action().iter().any(|a| !a.is_finite()),
                "the network did produce NaN"
            );
            let tr = r.transitions.last().unwrap();
            assert_eq!(
                (tr.from, tr.reason.clone()),
                (Mode::Walking, Reason::NonFiniteTarget)
            );
            assert_eq!(
                ctl.targets().map(|x| x.to_vec()),
                before,
                "previous finite targets kept"
            );
            assert_targets_safe(&ctl);
            // and DAMPING afterwards follows the measured pose, still finite
            step(&mut ctl, t);
            assert_targets_safe(&ctl);
            return;
        }
    }
    panic!("never reached DAMPING");
}
