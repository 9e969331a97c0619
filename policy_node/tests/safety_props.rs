//! Issue 23: the safety rules as properties.
//!
//! * `safety_prop_controller_*`: random interleavings of joint and IMU messages (valid,
//!   invalid, stale), `/cmd_vel` (non-finite too), operator requests, e-stop samples and ticks
//!   into the whole [`Controller`], with the default and with the PAL profile's parameters
//!   (`config/reemc_pal.yaml`: rate limit, IMU mount, no snap, no `auto_walk`), the invariants
//!   checked after every step by an oracle that knows only the rules.
//! * `safety_prop_exhaustive_mode_machine`: the [`ModeMachine`] over every event sequence up
//!   to a length, against a reference model that steps with the safety table
//!   (`safety_table.rs`, the README's table) alone, and against the same invariants.
//!
//! Each prints its case count (`launch_scripts/test` runs this file with `--nocapture`).

use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::Quaternion;
use msgs::sensor_msgs::{Imu, JointState};
use policy_node::core::contract::{Contract, Policy};
use policy_node::core::imu::ImuSample;
use policy_node::core::imu_check::CheckMode;
use policy_node::core::imu_mount::ImuMount;
use policy_node::core::safety::{
    Mode, ModeMachine, Operator, Reason, Request, SafetyParams, Transition,
};
use policy_node::core::safety_table::{self, Input, Outcome};
use policy_node::core::tick::{Controller, TickReport, SNAP_SAMPLES};
use policy_node::runtime::builder;
use policy_node::runtime::config::NodeConfig;
use policy_node::test_support::{contract_json, synthetic_weights};
use proptest::prelude::any;
use proptest::test_runner::{Config, TestCaseError, TestRunner};
use std::path::Path;
use std::time::Instant;

// ---- the controller, as the node builds it ---------------------------------------------------

/// The synthetic contract with a small network: the rules do not depend on its size, and the
/// debug build runs 10,000 cases in seconds.
fn small_policy() -> Policy {
    let mut j = contract_json();
    j["network"]["hidden_sizes"] = serde_json::json!([16, 16]);
    j["network"]["layers"] = serde_json::json!(["hidden_0", "hidden_1", "hidden_2"]);
    let contract =
        Contract::from_json(&j.to_string(), Path::new("small/policy.json")).expect("contract");
    let weights = synthetic_weights(&contract, 7);
    Policy { contract, weights }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Profile {
    Default,
    Pal,
}

fn config(profile: Profile) -> NodeConfig {
    let mut cfg = NodeConfig::default();
    if profile == Profile::Pal {
        let file = concat!(env!("CARGO_MANIFEST_DIR"), "/config/reemc_pal.yaml");
        let text = std::fs::read_to_string(file).expect("reemc_pal.yaml");
        cfg.merge_yaml(&text, file).expect("PAL parameters");
    }
    cfg
}

/// The controller as `main` builds it from the parameters (`runtime::builder`, the one
/// builder), and its IMU mount. The synthetic policy has no robot model, so the IMU mount
/// check is off here (with it on and no model the builder refuses every `walk`); the check
/// has its own tests (`core/imu_check.rs`, `tests/controller.rs`, the DDS suite).
fn controller(cfg: &NodeConfig) -> (Controller, ImuMount) {
    let mut cfg = cfg.clone();
    cfg.imu.imu_mount_check = CheckMode::Off;
    let ctl = builder::assemble(&cfg, small_policy(), None).expect("the builder");
    let mount = ImuMount::from_param(&cfg.imu.imu_mount).expect("imu_mount");
    (ctl, mount)
}

fn stamp(t: f64) -> Time {
    Time::from_nanos((t.max(0.0) * 1e9).round() as i64)
}

fn joint_state(c: &Contract, t: f64, msg: &JointMsg) -> JointState {
    let n = c.joints.len();
    let mut js = JointState {
        name: c.joints.iter().map(|j| j.name.clone()).collect(),
        position: c.joints.iter().map(|j| j.default).collect(),
        velocity: vec![0.0; n],
        ..Default::default()
    };
    js.header.stamp = stamp(t);
    match *msg {
        JointMsg::Valid { off, .. } => js.position.iter_mut().for_each(|p| *p += off),
        JointMsg::NonFinite => js.position[3] = f64::NAN,
        JointMsg::Missing => {
            js.name.remove(4);
            js.position.remove(4);
            js.velocity.remove(4);
        }
        JointMsg::WrongLength => {
            js.velocity.pop();
        }
    }
    js
}

/// A base pitched by `tilt`, as an IMU mounted `mount` reports it in `frame`.
fn imu(mount: &ImuMount, frame: &str, t: f64, msg: &ImuMsg) -> Imu {
    let tilt = match *msg {
        ImuMsg::Valid { tilt, .. } => tilt,
        _ => 0.0,
    };
    let base = ImuSample {
        stamp: stamp(t),
        orientation: [0.0, (tilt / 2.0).sin(), 0.0, (tilt / 2.0).cos()],
        gyro: [0.0, 0.0, 0.1],
    };
    let r = mount.from_base(base);
    let [x, y, z, w] = r.orientation;
    let mut m = Imu {
        orientation: Quaternion { x, y, z, w },
        ..Default::default()
    };
    m.header.frame_id = frame.to_owned();
    m.angular_velocity.x = r.gyro[0];
    m.angular_velocity.y = r.gyro[1];
    m.angular_velocity.z = r.gyro[2];
    match msg {
        ImuMsg::NonFinite => m.angular_velocity.y = f64::INFINITY,
        ImuMsg::ZeroQuat => {
            m.orientation = Quaternion {
                x: 0.0,
                y: 0.0,
                z: 0.0,
                w: 0.0,
            }
        }
        ImuMsg::Valid { .. } => {}
    }
    m.header.stamp = stamp(t);
    m
}

// ---- the steps ------------------------------------------------------------------------------

#[derive(Debug, Clone)]
enum JointMsg {
    /// Every joint `off` from the default pose; `stale`: it arrives already too old.
    Valid {
        off: f64,
        stale: bool,
    },
    NonFinite,
    Missing,
    WrongLength,
}

#[derive(Debug, Clone)]
enum ImuMsg {
    Valid { tilt: f64, stale: bool },
    NonFinite,
    ZeroQuat,
}

#[derive(Debug, Clone)]
enum Step {
    /// Time moves on by `dt`; fresh valid joints (`off` from the default) and IMU (`tilt`),
    /// then a tick: what a healthy robot does every period.
    Healthy {
        dt: f64,
        off: f64,
        tilt: f64,
    },
    /// Time moves on by `dt` and the controller ticks on what it has.
    Tick {
        dt: f64,
    },
    Joints(JointMsg),
    Imu(ImuMsg),
    Cmd([f64; 3]),
    Op(Operator),
    Estop(bool),
}

/// A step from one generated number. Proptest generates and shrinks plain `u64`s (cheap,
/// also in a debug build); each picks a step, the most common and harmless at 0, so shrinking
/// moves a failing case towards healthy ticks. A failure prints the decoded steps. A `calm`
/// case has half the faults and requests, so that the PAL profile's slow stand (4 s, then an
/// operator `walk`) is often reached and walked.
fn decode(x: u64, calm: bool) -> Step {
    fn pick<T: Copy>(x: u64, from: &[(u64, T)]) -> T {
        let total: u64 = from.iter().map(|(w, _)| w).sum();
        let mut r = x % total;
        for (w, v) in from {
            if r < *w {
                return *v;
            }
            r -= w;
        }
        unreachable!()
    }
    fn unit(x: u64) -> f64 {
        (x % 1000) as f64 / 1000.0
    }
    // a period, a few, and stalls (long enough to finish the PAL profile's 4 s ramp in a few)
    let dt = |x: u64| pick(x, &[(5, 0.02), (1, 0.06), (3, 0.5), (2, 1.5)]);
    // at the default, within the default profile's snap (0.05), beyond it, far
    let off = |x: u64| pick(x, &[(1, 0.0), (1, 0.02), (1, 0.08), (1, -0.3)]);
    let tilt = |x: u64| match x % 20 {
        0..=14 => 0.0,
        15..=18 => unit(x / 20) - 0.5,
        _ => 1.0, // beyond the contract's 0.8: a fall
    };
    let cmd = |x: u64| match x % 10 {
        0..=5 => 4.0 * unit(x / 10) - 2.0,
        6 => f64::NAN,
        7 => f64::INFINITY,
        8 => f64::NEG_INFINITY,
        _ => 1e300,
    };
    let (kind, r) = if calm {
        (x % 46, x / 46)
    } else {
        (x % 23, x / 23)
    };
    match kind {
        0..=11 | 23.. => Step::Healthy {
            dt: dt(r),
            off: off(r / 11),
            tilt: tilt(r / 44),
        },
        12 => Step::Tick { dt: dt(r) },
        13 => Step::Joints(match r % 7 {
            0..=3 => JointMsg::Valid {
                off: off(r / 7),
                stale: r / 28 % 2 == 1,
            },
            4 => JointMsg::NonFinite,
            5 => JointMsg::Missing,
            _ => JointMsg::WrongLength,
        }),
        14 => Step::Imu(match r % 6 {
            0..=3 => ImuMsg::Valid {
                tilt: tilt(r / 6),
                stale: r / 42 % 2 == 1,
            },
            4 => ImuMsg::NonFinite,
            _ => ImuMsg::ZeroQuat,
        }),
        15 | 16 => Step::Cmd([cmd(r), cmd(r / 10_007), cmd(r / 100_140_049)]),
        17..=20 => Step::Op([Operator::Walk, Operator::Stop, Operator::Reset][(r % 3) as usize]),
        _ => Step::Estop(r % 2 == 0),
    }
}

// ---- the oracle: the rules, nothing of the implementation --------------------------

/// Where the e-stop rule stands: after an engaged sample, no WALKING until release, then
/// `reset`, then `walk` (or `auto_walk` after a full stand).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum EstopPhase {
    Free,
    NeedRelease,
    NeedReset,
    NeedWalk,
}

#[derive(Debug, Clone)]
struct Oracle {
    p: SafetyParams,
    period: f64,
    lower: Vec<f64>,
    upper: Vec<f64>,
    max_rate: Option<Vec<f64>>,
    estop: bool,
    /// DAMPING asked for (stop, e-stop) or reached, and no `reset` since.
    damping: bool,
    /// DAMPING asked for or reached once: `auto_walk` may no longer start WALKING.
    ever_damped: bool,
    /// A `walk` received, e-stop released and not damping, since the latest `reset` and the
    /// latest DAMPING, and not used yet.
    walk_ok: bool,
    phase: EstopPhase,
    /// Since the last tick: an engaged sample; a `reset` that may leave DAMPING.
    engaged_since_tick: bool,
    reset_since_tick: bool,
    /// STANDING began at this time; whether it snapped to the default pose (no ramp), and
    /// while it may still: the mean pose of its samples and how many (`SNAP_SAMPLES`).
    standing: Option<(f64, bool)>,
    snap_window: Option<(Vec<f64>, u32)>,
    defaults: Vec<f64>,
    /// The last joint offset fed (valid), for STANDING's start.
    last_off: f64,
    /// The previous tick's mode and targets.
    prev: Option<(Mode, Option<Vec<f64>>)>,
    walks: u64,
}

impl Oracle {
    fn new(ctl: &Controller, max_rate: Option<Vec<f64>>) -> Oracle {
        let c = &ctl.policy().contract;
        Oracle {
            p: *ctl.params(),
            period: c.control_period_s,
            lower: c.joints.iter().map(|j| j.lower).collect(),
            upper: c.joints.iter().map(|j| j.upper).collect(),
            max_rate,
            estop: false,
            damping: false,
            ever_damped: false,
            walk_ok: false,
            phase: EstopPhase::Free,
            engaged_since_tick: false,
            reset_since_tick: false,
            standing: None,
            snap_window: None,
            defaults: c.joints.iter().map(|j| j.default).collect(),
            last_off: f64::NAN,
            prev: None,
            walks: 0,
        }
    }

    /// The joint positions of the last valid sample fed (as `joint_state` builds them).
    fn pose(&self) -> Vec<f64> {
        self.defaults.iter().map(|d| d + self.last_off).collect()
    }

    fn operator(&mut self, op: Operator) {
        match op {
            Operator::Walk => {
                if !self.damping && !self.estop {
                    self.walk_ok = true;
                    if self.phase == EstopPhase::NeedWalk {
                        self.phase = EstopPhase::Free;
                    }
                }
            }
            Operator::Stop => {
                self.damping = true;
                self.ever_damped = true;
                self.walk_ok = false;
            }
            Operator::Reset => {
                self.walk_ok = false;
                if self.damping && !self.estop {
                    self.damping = false;
                    self.reset_since_tick = true;
                    if self.phase == EstopPhase::NeedReset {
                        self.phase = EstopPhase::NeedWalk;
                    }
                }
            }
        }
    }

    fn estop(&mut self, engaged: bool) {
        self.estop = engaged;
        if engaged {
            self.damping = true;
            self.ever_damped = true;
            self.walk_ok = false;
            self.engaged_since_tick = true;
            self.phase = EstopPhase::NeedRelease;
        } else if self.phase == EstopPhase::NeedRelease {
            self.phase = EstopPhase::NeedReset;
        }
    }

    fn tick(
        &mut self,
        before: Mode,
        now: f64,
        r: &TickReport,
        targets: Option<&[f64]>,
    ) -> Result<(), String> {
        let tr = &r.transitions;
        // A STANDING that did not snap on its first sample decides again on the mean of its
        // first samples, at each tick it is still STANDING once the sensors are judged (a
        // WALKING that starts this tick starts after that).
        let entered = tr.iter().any(|t| t.to == Mode::Standing);
        let left = tr
            .iter()
            .any(|t| t.from == Mode::Standing && t.to != Mode::Walking);
        if before == Mode::Standing && !entered && !left {
            if let Some((mut mean, mut n)) = self.snap_window.take() {
                n += 1;
                let k = f64::from(n);
                for (m, x) in mean.iter_mut().zip(self.pose()) {
                    *m += (x - *m) / k;
                }
                let off = mean
                    .iter()
                    .zip(&self.defaults)
                    .map(|(m, d)| (m - d).abs())
                    .fold(0.0, f64::max);
                if off <= self.p.stand_snap_rad {
                    if let Some((_, snapped)) = self.standing.as_mut() {
                        *snapped = true;
                    }
                } else if n < SNAP_SAMPLES {
                    self.snap_window = Some((mean, n));
                }
            }
        } else if !entered {
            self.snap_window = None;
        }
        // An engaged sample: DAMPING by this tick.
        if self.engaged_since_tick
            && before != Mode::Damping
            && !tr.iter().any(|t| t.to == Mode::Damping)
        {
            return Err(format!("e-stop engaged, but the tick did not damp: {tr:?}"));
        }
        let mut mode = before;
        for t in tr {
            if t.from != mode {
                return Err(format!("transition from {} in {mode}", t.from));
            }
            mode = t.to;
            if t.from == Mode::Damping
                && !(t.reason == Reason::OperatorReset && self.reset_since_tick && !self.estop)
            {
                return Err(format!("DAMPING left without a reset: {t}"));
            }
            if t.to == Mode::Standing {
                let off = self.last_off.abs();
                let snapped = self.p.stand_snap_rad > 0.0 && off <= self.p.stand_snap_rad;
                self.standing = Some((t.at, snapped));
                self.snap_window =
                    (!snapped && self.p.stand_snap_rad > 0.0).then(|| (self.pose(), 1));
            }
            if t.to == Mode::Walking {
                self.walking(t, now)?;
            }
        }
        if mode != r.mode {
            return Err(format!(
                "report says {}, transitions lead to {mode}",
                r.mode
            ));
        }
        if r.mode == Mode::Damping {
            self.damping = true;
            self.ever_damped = true;
            self.walk_ok = false;
        }
        self.engaged_since_tick = false;
        self.reset_since_tick = false;
        // Targets: finite, within the limits, within the rate limit where it is on.
        if let Some(x) = targets {
            for (i, v) in x.iter().enumerate() {
                if !(v.is_finite() && *v >= self.lower[i] && *v <= self.upper[i]) {
                    return Err(format!(
                        "target {i} = {v} outside [{}, {}]",
                        self.lower[i], self.upper[i]
                    ));
                }
            }
            if let (Some(rate), Some((pm, Some(px)))) = (&self.max_rate, &self.prev) {
                let limited = matches!(r.mode, Mode::Standing | Mode::Walking);
                if limited && *pm != Mode::Waiting {
                    for i in 0..x.len() {
                        let step = (x[i] - px[i]).abs();
                        if step > rate[i] * self.period + 1e-9 {
                            return Err(format!(
                                "target {i} moved {step} > {} in a tick",
                                rate[i] * self.period
                            ));
                        }
                    }
                }
            }
        } else if matches!(r.mode, Mode::Standing | Mode::Walking) {
            return Err(format!("{} without targets", r.mode));
        }
        self.prev = Some((r.mode, targets.map(<[f64]>::to_vec)));
        Ok(())
    }

    /// WALKING entered: after a `walk` since the latest reset and DAMPING, or by `auto_walk`
    /// after the whole stand of the first start-up (never after any DAMPING: a reset never
    /// starts motion by itself); and not before release, reset, walk after an e-stop.
    fn walking(&mut self, t: &Transition, now: f64) -> Result<(), String> {
        self.walks += 1;
        if t.from != Mode::Standing {
            return Err(format!("WALKING from {}", t.from));
        }
        let (since, snapped) = self.standing.ok_or("WALKING without STANDING")?;
        let elapsed = now - since + 1e-6;
        let ramp = if snapped { 0.0 } else { self.p.stand_ramp_s };
        match t.reason {
            Reason::OperatorWalk => {
                if !self.walk_ok {
                    return Err(
                        "WALKING on a walk not received since the latest reset and stop".into(),
                    );
                }
                if elapsed < ramp {
                    return Err(format!("WALKING {elapsed} s into a {ramp} s ramp"));
                }
            }
            Reason::StandComplete => {
                if !self.p.auto_walk {
                    return Err("WALKING by itself without auto_walk".into());
                }
                if self.ever_damped {
                    return Err(
                        "WALKING by itself after a DAMPING (auto_walk after a reset)".into(),
                    );
                }
                if elapsed < ramp + self.p.stand_settle_s {
                    return Err(format!(
                        "auto walk {elapsed} s after STANDING (ramp {ramp})"
                    ));
                }
            }
            ref r => return Err(format!("WALKING for {r:?}")),
        }
        if self.phase != EstopPhase::Free {
            return Err(format!("WALKING after an e-stop, at {:?}", self.phase));
        }
        self.walk_ok = false;
        Ok(())
    }
}

// ---- one case -------------------------------------------------------------------------------

#[derive(Debug, Default, Clone, Copy)]
struct Tally {
    cases: u64,
    steps: u64,
    walked: u64,
    damped_by_estop: u64,
    exec_s: f64,
}

/// What every case of one profile starts from: the controller as `main` builds it.
struct Setup {
    ctl: Controller,
    mount: ImuMount,
    max_rate: Option<Vec<f64>>,
    /// The frame the IMU's samples name: the one the profile's `imu_frame_id` asks for.
    imu_frame: String,
}

impl Setup {
    fn new(profile: Profile) -> Setup {
        let cfg = config(profile);
        let (ctl, mount) = controller(&cfg);
        // the limits `equip` gives the controller, for the oracle
        let max_rate = cfg.targets.target_rate_limit.then(|| {
            use policy_node::core::target_rate::{limits_for, profile_limits, DEFAULT_PROFILE};
            let names: Vec<String> = ctl
                .policy()
                .contract
                .joint_names()
                .map(String::from)
                .collect();
            let limits = profile_limits(DEFAULT_PROFILE).expect("profile");
            limits_for(&names, &cfg.targets.target_max_rate, &limits).expect("limits")
        });
        Setup {
            ctl,
            mount,
            max_rate,
            imu_frame: cfg.imu.imu_frame_id.clone(),
        }
    }
}

fn run_case(setup: &Setup, steps: &[Step], tally: &mut Tally) -> Result<(), TestCaseError> {
    let t0 = Instant::now();
    let mut ctl = setup.ctl.clone();
    let mount = setup.mount;
    let frame = setup.imu_frame.as_str();
    let max_rate = setup.max_rate.clone();
    let mut o = Oracle::new(&ctl, max_rate);
    let contract = ctl.policy().contract.clone();
    let mut t = 0.0;
    for (i, s) in steps.iter().enumerate() {
        let fail = |e: String| TestCaseError::fail(format!("step {i} {s:?}: {e}"));
        let mut tick_at = None;
        match s {
            Step::Healthy { dt, off, tilt } => {
                t += dt;
                let j = JointMsg::Valid {
                    off: *off,
                    stale: false,
                };
                ctl.on_joint_state(&joint_state(&contract, t, &j), t)
                    .map_err(|e| fail(e.to_string()))?;
                o.last_off = *off;
                let m = ImuMsg::Valid {
                    tilt: *tilt,
                    stale: false,
                };
                ctl.on_imu(&imu(&mount, frame, t, &m), t)
                    .map_err(|e| fail(e.to_string()))?;
                // the e-stop relay's heartbeat comes with the sensors (its level is unchanged:
                // an `Estop` step changes it); sensors go stale (0.1 s) before it (0.5 s)
                ctl.estop_heard(t);
                tick_at = Some(t);
            }
            Step::Tick { dt } => {
                t += dt;
                tick_at = Some(t);
            }
            Step::Joints(j) => {
                let at = match j {
                    JointMsg::Valid { stale: true, .. } => t - 1.0,
                    _ => t,
                };
                if ctl
                    .on_joint_state(&joint_state(&contract, at, j), at)
                    .is_ok()
                {
                    if let JointMsg::Valid { off, .. } = j {
                        o.last_off = *off;
                    }
                }
            }
            Step::Imu(m) => {
                let at = match m {
                    ImuMsg::Valid { stale: true, .. } => t - 1.0,
                    _ => t,
                };
                let _ = ctl.on_imu(&imu(&mount, frame, at, m), at);
            }
            Step::Cmd(v) => {
                let mode = ctl.mode();
                let finite = v.iter().all(|x| x.is_finite());
                let r = ctl.on_command(*v, t);
                if !finite && r.is_ok() {
                    return Err(fail(format!("non-finite command {v:?} accepted")));
                }
                if ctl.mode() != mode {
                    return Err(fail("a command changed the mode".into()));
                }
            }
            Step::Op(op) => {
                let r = ctl.on_operator(*op);
                let damping_or_engaged = o.damping || o.estop;
                if *op == Operator::Walk && damping_or_engaged && !matches!(r, Request::Refused(_))
                {
                    return Err(fail(format!("walk in DAMPING or e-stop engaged: {r:?}")));
                }
                o.operator(*op);
            }
            Step::Estop(b) => {
                let before = ctl.estop();
                let changed = ctl.on_estop(*b);
                if changed != (before != *b) {
                    return Err(fail("e-stop change misreported".into()));
                }
                o.estop(*b);
                if *b && ctl.mode() != Mode::Damping && !ctl.estop_pending() {
                    return Err(fail("engaged, and nothing to damp at once".into()));
                }
            }
        }
        if let Some(now) = tick_at {
            let before = ctl.mode();
            let engaged = o.engaged_since_tick;
            let r = ctl.tick(now);
            if engaged && before != Mode::Damping {
                tally.damped_by_estop += 1;
            }
            o.tick(before, now, &r, ctl.targets()).map_err(fail)?;
            if ctl.estop_pending() {
                return Err(fail("an e-stop still pending after a tick".into()));
            }
        }
        tally.steps += 1;
    }
    tally.walked += o.walks;
    tally.cases += 1;
    tally.exec_s += t0.elapsed().as_secs_f64();
    Ok(())
}

fn run_profile(profile: Profile, cases: u32) {
    let t0 = Instant::now();
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 2000,
        ..Config::default()
    };
    let mut runner = TestRunner::new(config);
    let tally = std::cell::RefCell::new(Tally::default());
    let setup = Setup::new(profile);
    let numbers = proptest::collection::vec(any::<u64>(), 1..100);
    let result = runner.run(&numbers, |xs| {
        let calm = xs[0] % 2 == 0;
        let steps: Vec<Step> = xs.into_iter().map(|x| decode(x, calm)).collect();
        run_case(&setup, &steps, &mut tally.borrow_mut())
            .map_err(|e| TestCaseError::fail(format!("{e}\nsteps: {steps:#?}")))
    });
    let t = *tally.borrow();
    println!(
        "safety properties, {profile:?} parameters: {cases} generated cases ({} runs incl. \
         shrinking), {} steps, {} walks, {} e-stop dampings, {:.1} s ({:.1} s in the cases)",
        t.cases,
        t.steps,
        t.walked,
        t.damped_by_estop,
        t0.elapsed().as_secs_f64(),
        t.exec_s
    );
    if let Err(e) = result {
        panic!("{e}");
    }
    // guards on the generator: the rules are only tested where the cases go
    assert!(t.walked > u64::from(cases) / 20, "too few walks: {t:?}");
    assert!(
        t.damped_by_estop > u64::from(cases) / 10,
        "too few e-stops: {t:?}"
    );
}

/// 5,000 + 5,000 generated cases: CI runs at least 10,000.
const CASES_PER_PROFILE: u32 = 5000;

#[test]
fn safety_prop_controller_default_parameters() {
    run_profile(Profile::Default, CASES_PER_PROFILE);
}

#[test]
fn safety_prop_controller_pal_parameters() {
    run_profile(Profile::Pal, CASES_PER_PROFILE);
}

// ---- the mode machine, exhaustively, against the table -------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Ev {
    Walk,
    Stop,
    Reset,
    EstopOn,
    EstopOff,
    /// Ticks one second apart (ramp 1 s, settle 1 s): sensors fine, bad, a fall, or fine with
    /// a non-finite target.
    TickOk,
    TickBad,
    TickFall,
    TickNonFinite,
}

const EVENTS: [Ev; 9] = [
    Ev::Walk,
    Ev::Stop,
    Ev::Reset,
    Ev::EstopOn,
    Ev::EstopOff,
    Ev::TickOk,
    Ev::TickBad,
    Ev::TickFall,
    Ev::TickNonFinite,
];

/// The reference model: it knows the table and nothing else.
#[derive(Debug, Clone)]
struct Model {
    /// The mode the requests so far lead to (the machine's `pending_mode`).
    mode: Mode,
    estop: bool,
    walk: bool,
    /// STANDING since (s), ramp skipped.
    standing: Option<(f64, bool)>,
    /// DAMPING reached once: the table's `auto_walk` row applies to the first start-up only.
    damped: bool,
}

impl Model {
    fn apply(&mut self, input: Input) -> Result<Outcome, String> {
        let o = safety_table::outcome(input, self.mode);
        match o {
            Outcome::Never => {
                return Err(format!(
                    "the table says {input:?} never arises in {}",
                    self.mode
                ))
            }
            Outcome::To(m) => {
                self.mode = m;
                if m == Mode::Damping {
                    self.walk = false;
                    self.damped = true;
                }
            }
            Outcome::Remembered => self.walk = true,
            Outcome::Forgets => self.walk = false,
            Outcome::Stays | Outcome::Refused => {}
        }
        Ok(o)
    }
}

/// Everything the exhaustive walk carries from one event to the next.
#[derive(Debug, Clone)]
struct World {
    m: ModeMachine,
    model: Model,
    oracle: MachineOracle,
    now: f64,
}

/// The invariants, on the machine's transitions.
#[derive(Debug, Clone)]
struct MachineOracle {
    walk_ok: bool,
    damping: bool,
    estop: bool,
    engaged_since_tick: bool,
    reset_since_tick: bool,
    phase: EstopPhase,
    /// DAMPING asked for or reached once.
    ever_damped: bool,
}

fn request_matches(o: Outcome, r: Request) -> bool {
    matches!(
        (o, r),
        (Outcome::Refused, Request::Refused(_))
            | (Outcome::To(_) | Outcome::Remembered, Request::Accepted)
            | (Outcome::Stays | Outcome::Forgets, Request::NoEffect)
    )
}

fn step_world(w: &mut World, ev: Ev, p: &SafetyParams, snap: bool) -> Result<(), String> {
    let o = &mut w.oracle;
    match ev {
        Ev::Walk | Ev::Stop | Ev::Reset => {
            let (op, input) = match ev {
                Ev::Walk if w.model.estop => (Operator::Walk, Input::WalkEstopEngaged),
                Ev::Walk => (Operator::Walk, Input::Walk),
                Ev::Stop => (Operator::Stop, Input::Stop),
                _ if w.model.estop => (Operator::Reset, Input::ResetEstopEngaged),
                _ => (Operator::Reset, Input::Reset),
            };
            let r = w.m.request(op);
            let out = w.model.apply(input)?;
            if !request_matches(out, r) {
                return Err(format!("{op:?}: the table says {out:?}, the machine {r:?}"));
            }
            match op {
                Operator::Walk if !o.damping && !o.estop => {
                    o.walk_ok = true;
                    if o.phase == EstopPhase::NeedWalk {
                        o.phase = EstopPhase::Free;
                    }
                }
                Operator::Walk => {}
                Operator::Stop => {
                    o.damping = true;
                    o.ever_damped = true;
                    o.walk_ok = false;
                }
                Operator::Reset => {
                    o.walk_ok = false;
                    if o.damping && !o.estop {
                        o.damping = false;
                        o.reset_since_tick = true;
                        if o.phase == EstopPhase::NeedReset {
                            o.phase = EstopPhase::NeedWalk;
                        }
                    }
                }
            }
        }
        Ev::EstopOn | Ev::EstopOff => {
            let b = ev == Ev::EstopOn;
            w.m.estop_sample(b);
            w.model.apply(if b {
                Input::EstopEngaged
            } else {
                Input::EstopReleased
            })?;
            w.model.estop = b;
            o.estop = b;
            if b {
                o.damping = true;
                o.ever_damped = true;
                o.walk_ok = false;
                o.engaged_since_tick = true;
                o.phase = EstopPhase::NeedRelease;
            } else if o.phase == EstopPhase::NeedRelease {
                o.phase = EstopPhase::NeedReset;
            }
        }
        Ev::TickOk | Ev::TickBad | Ev::TickFall | Ev::TickNonFinite => {
            w.now += 1.0;
            let now = w.now;
            let before = w.m.mode();
            let mut out = Vec::new();
            w.m.apply_pending(now, &mut out);
            if w.m.mode() != w.model.mode {
                return Err(format!(
                    "after the requests: machine {}, table {}",
                    w.m.mode(),
                    w.model.mode
                ));
            }
            let (fault, fall, input) = match ev {
                Ev::TickBad => (
                    Some(Reason::StaleImu { age_s: 1.0 }),
                    None,
                    Input::SensorsBad,
                ),
                Ev::TickFall => (
                    None,
                    Some(Reason::Fall {
                        tilt_rad: 1.0,
                        max_tilt_rad: 0.8,
                    }),
                    Input::Fall,
                ),
                _ => (None, None, Input::SensorsOk),
            };
            if w.m.sensors(fault, fall, now, &mut out) && snap {
                w.m.skip_ramp();
            }
            let was = w.model.mode;
            w.model.apply(input)?;
            if was == Mode::Waiting && w.model.mode != Mode::Waiting {
                w.model.standing = Some((now, snap));
            }
            if w.m.stand(p, now, &mut out) {
                // (the controller starts the gait here)
            }
            if w.model.mode == Mode::Standing {
                let (since, skipped) = w.model.standing.expect("standing");
                let elapsed = now - since + 1e-9;
                let ramp = if skipped { 0.0 } else { p.stand_ramp_s };
                let input = if elapsed >= ramp && w.model.walk {
                    Input::RampDoneWalk
                } else if elapsed >= ramp + p.stand_settle_s && p.auto_walk && !w.model.damped {
                    Input::StandDoneAutoWalk
                } else {
                    Input::StillStanding
                };
                if w.model.apply(input)? == Outcome::To(Mode::Walking) {
                    w.model.walk = false;
                }
            }
            if ev == Ev::TickNonFinite && matches!(w.m.mode(), Mode::Standing | Mode::Walking) {
                w.m.non_finite_target(now, &mut out);
                w.model.apply(Input::NonFiniteTarget)?;
            }
            if w.m.mode() != w.model.mode || w.m.walk_requested() != w.model.walk {
                return Err(format!(
                    "after the tick: machine {} (walk {}), table {} (walk {})",
                    w.m.mode(),
                    w.m.walk_requested(),
                    w.model.mode,
                    w.model.walk
                ));
            }
            // the invariants
            let o = &mut w.oracle;
            if o.engaged_since_tick
                && before != Mode::Damping
                && !out.iter().any(|t| t.to == Mode::Damping)
            {
                return Err("e-stop engaged, the tick did not damp".into());
            }
            for t in &out {
                if t.from == Mode::Damping
                    && !(t.reason == Reason::OperatorReset && o.reset_since_tick && !o.estop)
                {
                    return Err(format!("DAMPING left without a reset: {t}"));
                }
                if t.to == Mode::Walking {
                    let ok = match t.reason {
                        Reason::OperatorWalk => o.walk_ok,
                        // a reset never starts motion by itself: auto_walk before any DAMPING
                        Reason::StandComplete => p.auto_walk && !o.ever_damped,
                        _ => false,
                    };
                    if !ok || t.from != Mode::Standing {
                        return Err(format!("WALKING not asked for: {t}"));
                    }
                    if o.phase != EstopPhase::Free {
                        return Err(format!("WALKING after an e-stop at {:?}", o.phase));
                    }
                    o.walk_ok = false;
                }
            }
            if w.m.mode() == Mode::Damping {
                o.damping = true;
                o.ever_damped = true;
                o.walk_ok = false;
            }
            o.engaged_since_tick = false;
            o.reset_since_tick = false;
        }
    }
    if w.m.pending_mode() != w.model.mode || w.m.estop() != w.model.estop {
        return Err(format!(
            "machine pending {} (e-stop {}), table {} (e-stop {})",
            w.m.pending_mode(),
            w.m.estop(),
            w.model.mode,
            w.model.estop
        ));
    }
    Ok(())
}

/// Depth-first over every sequence of `EVENTS` up to `depth`; returns the sequences checked.
fn explore(w: &World, depth: usize, p: &SafetyParams, snap: bool, path: &mut Vec<Ev>) -> u64 {
    if depth == 0 {
        return 1;
    }
    let mut n = 1; // this prefix
    for ev in EVENTS {
        let mut next = w.clone();
        path.push(ev);
        if let Err(e) = step_world(&mut next, ev, p, snap) {
            panic!("sequence {path:?}: {e}");
        }
        n += explore(&next, depth - 1, p, snap, path);
        path.pop();
    }
    n
}

/// Where the exhaustive walk starts: WAITING, and states a short prefix reaches (so that a
/// path like WALKING → e-stop → release → reset → walk fits in the depth).
const STARTS: [(&str, &[Ev]); 4] = [
    ("WAITING", &[]),
    (
        "WALKING",
        &[Ev::TickOk, Ev::Walk, Ev::TickOk, Ev::TickOk, Ev::TickOk],
    ),
    (
        "WALKING, e-stop latched",
        &[
            Ev::TickOk,
            Ev::Walk,
            Ev::TickOk,
            Ev::TickOk,
            Ev::TickOk,
            Ev::EstopOn,
            Ev::TickOk,
        ],
    ),
    (
        "WALKING by auto_walk, then stopped",
        &[
            Ev::TickOk,
            Ev::TickOk,
            Ev::TickOk,
            Ev::TickOk,
            Ev::Stop,
            Ev::TickOk,
        ],
    ),
];

fn world() -> World {
    World {
        m: ModeMachine::new(),
        model: Model {
            mode: Mode::Waiting,
            estop: false,
            walk: false,
            standing: None,
            damped: false,
        },
        oracle: MachineOracle {
            walk_ok: false,
            damping: false,
            estop: false,
            engaged_since_tick: false,
            reset_since_tick: false,
            phase: EstopPhase::Free,
            ever_damped: false,
        },
        now: 0.0,
    }
}

#[test]
fn safety_prop_exhaustive_mode_machine() {
    const DEPTH: usize = 6;
    let t0 = Instant::now();
    let mut total = 0;
    let mut sets = 0;
    for auto_walk in [false, true] {
        for snap in [false, true] {
            let p = SafetyParams {
                stand_ramp_s: 1.0,
                stand_settle_s: 1.0,
                auto_walk,
                ..policy_node::test_support::quick_safety_params()
            };
            for (name, prefix) in STARTS {
                let mut w = world();
                for (i, ev) in prefix.iter().enumerate() {
                    if let Err(e) = step_world(&mut w, *ev, &p, snap) {
                        panic!("start {name:?}, prefix {:?}: {e}", &prefix[..=i]);
                    }
                }
                // the prefix leads where its name says
                let expect = match name {
                    "WAITING" => Mode::Waiting,
                    "WALKING" => Mode::Walking,
                    _ => Mode::Damping,
                };
                assert_eq!(w.m.mode(), expect, "start {name:?}");
                total += explore(&w, DEPTH, &p, snap, &mut prefix.to_vec());
                sets += 1;
            }
        }
    }
    let full = sets * EVENTS.len().pow(DEPTH as u32) as u64;
    println!(
        "safety properties, mode machine: every sequence of up to {DEPTH} of {} events from {} \
         start states, 4 parameter sets: {total} sequences ({full} of length {DEPTH}), {:.2} s",
        EVENTS.len(),
        STARTS.len(),
        t0.elapsed().as_secs_f64()
    );
}

/// The sequence the issue named, spelled out: WALKING by `auto_walk`, e-stop, release, reset,
/// the stand done: no WALKING until an operator `walk`.
#[test]
fn auto_walk_acts_on_the_first_start_up_only() {
    let p = SafetyParams {
        stand_ramp_s: 1.0,
        stand_settle_s: 1.0,
        auto_walk: true,
        ..policy_node::test_support::quick_safety_params()
    };
    let mut w = world();
    let run = |w: &mut World, evs: &[Ev]| {
        for ev in evs {
            step_world(w, *ev, &p, false).unwrap();
        }
    };
    run(&mut w, &[Ev::TickOk, Ev::TickOk, Ev::TickOk]);
    assert_eq!(w.m.mode(), Mode::Walking, "auto_walk on the first start-up");
    run(&mut w, &[Ev::EstopOn, Ev::TickOk]);
    assert_eq!(w.m.mode(), Mode::Damping);
    // release, reset: WAITING, and STANDING in the same tick (the sensors are fine)
    run(&mut w, &[Ev::EstopOff, Ev::Reset, Ev::TickOk]);
    assert_eq!(w.m.mode(), Mode::Standing);
    run(
        &mut w,
        &[Ev::TickOk, Ev::TickOk, Ev::TickOk, Ev::TickOk, Ev::TickOk],
    );
    assert_eq!(
        w.m.mode(),
        Mode::Standing,
        "a reset never starts motion by itself"
    );
    run(&mut w, &[Ev::Walk, Ev::TickOk]);
    assert_eq!(w.m.mode(), Mode::Walking);
}
