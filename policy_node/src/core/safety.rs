//! Safety: the mode state machine (DESIGN §6, [`ModeMachine`]) and the guards every published
//! target passes.
//!
//! ```text
//!  WAITING ──fresh valid joints+IMU──▶ STANDING ──ramp done (+settle, auto_walk) or "walk"──▶ WALKING
//!     ▲                                   │                                                    │
//!     └──────── "reset" ──── DAMPING ◀────┴── stale sensors / invalid input / fall / "stop" ───┘
//! ```
//! DAMPING latches until an operator `reset`. In DAMPING the targets follow the measured joint
//! positions (the PD then only damps: "soften") while joint data is fresh and valid, and hold the
//! last targets otherwise; `hold` mode always holds.
//!
//! Intent does not outlive a stop (issue 23; ISO 13850: resetting an emergency stop must not by
//! itself start motion): entering DAMPING forgets every pending request, a `walk` received in
//! DAMPING or while the e-stop is engaged is refused, and `reset` forgets a `walk` received
//! before it. Requests and e-stop samples take effect in the order they arrive
//! ([`ModeMachine::request`], [`ModeMachine::estop_sample`]): any engaged sample, however short,
//! latches DAMPING for the next tick ([`ModeMachine::apply_pending`]) even if a release came
//! since. `safety_table.rs` has every input × mode.
//!
//! Every target leaving the node is finite and inside the contract's `[lower, upper]`.

use crate::core::contract::Contract;
use crate::core::payload::Bounded;
use serde::Serialize;

/// The controller's mode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Mode {
    /// No fresh, valid sensor data yet; nothing is commanded.
    #[default]
    Waiting,
    /// Ramping from the measured pose to the contract's default pose.
    Standing,
    /// Running the policy.
    Walking,
    /// Stopped after a fault or an operator stop; latches until `reset`.
    Damping,
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Mode::Waiting => "WAITING",
            Mode::Standing => "STANDING",
            Mode::Walking => "WALKING",
            Mode::Damping => "DAMPING",
        })
    }
}

/// What DAMPING does with the targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DampingBehavior {
    /// Targets follow the measured positions (pure damping from the PD's kd) while joint data
    /// is fresh; hold the last targets otherwise.
    Soften,
    /// Hold the targets of the moment DAMPING began.
    Hold,
}

/// Operator requests (the `/policy/operator` topic: `walk`, `stop`, `reset`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Operator {
    /// Start walking once standing (needed when `auto_walk` is off).
    Walk,
    /// Go to DAMPING now.
    Stop,
    /// Leave DAMPING for WAITING (then STANDING again).
    Reset,
}

impl std::str::FromStr for Operator {
    type Err = String;
    /// Case-insensitive, surrounding white space ignored. The error shows the request bounded
    /// (it comes from the network and is logged).
    fn from_str(s: &str) -> Result<Self, String> {
        let req = s.trim();
        let is = |name: &str| req.eq_ignore_ascii_case(name);
        if is("walk") || is("start") {
            Ok(Operator::Walk)
        } else if is("stop") || is("damp") {
            Ok(Operator::Stop)
        } else if is("reset") {
            Ok(Operator::Reset)
        } else {
            Err(format!(
                "unknown operator request {}; expected walk, stop or reset",
                Bounded(req)
            ))
        }
    }
}

/// What became of an operator request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Request {
    /// It changes the mode (at the next tick at the latest) or is remembered (`walk`).
    Accepted,
    /// Nothing to do in this mode (`stop` in DAMPING, `reset` outside it, `walk` while
    /// walking); a `reset` still forgets a remembered `walk`.
    NoEffect,
    /// Refused (logged and counted by the caller).
    Refused(Refusal),
}

/// Why a request was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Refusal {
    /// `walk` or `reset` while the emergency stop is engaged.
    EstopEngaged,
    /// `walk` in DAMPING: only a `walk` after the `reset` counts.
    Damping,
    /// `walk` after the IMU mount check found the configured `imu_mount` wrong (imu_check.rs).
    ImuMountCheck,
    /// `walk` while the IMU mount check is asked for (`check`/`apply`) but cannot run: no
    /// robot model (`mjcf_path ""`).
    MountCheckCannotRun,
    /// `walk` after an IMU sample named another frame than `imu_frame_id` (a wrong mount that
    /// gravity cannot show, a yaw error among them).
    ImuFrame,
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Refusal::EstopEngaged => "the emergency stop is engaged",
            Refusal::Damping => "DAMPING; send reset first, then walk",
            Refusal::ImuMountCheck => {
                "the IMU mount check failed: the configured imu_mount disagrees with gravity \
                 from the legs (see imu_mount_check in /policy/state)"
            }
            Refusal::MountCheckCannotRun => {
                "the IMU mount check cannot run without the robot's MJCF (mjcf_path): set it, or \
                 imu_mount_check: off to walk unchecked"
            }
            Refusal::ImuFrame => {
                "the IMU's frame_id is not imu_frame_id: the configured imu_mount is for another \
                 frame (see imu_frame in /policy/state)"
            }
        })
    }
}

/// Why a transition happened.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Reason {
    SensorsReady,
    StandComplete,
    OperatorWalk,
    OperatorStop,
    OperatorReset,
    StaleJoints {
        age_s: f64,
    },
    StaleImu {
        age_s: f64,
    },
    /// The e-stop relay's heartbeat is missing (`estop_timeout_s`).
    StaleEstop {
        age_s: f64,
    },
    InvalidInput {
        detail: String,
    },
    Fall {
        tilt_rad: f64,
        max_tilt_rad: f64,
    },
    BaseTooLow {
        height_m: f64,
        min_height_m: f64,
    },
    NonFiniteTarget,
    EmergencyStop,
}

impl std::fmt::Display for Reason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reason::SensorsReady => write!(f, "fresh joint and IMU data"),
            Reason::StandComplete => write!(f, "stand ramp complete"),
            Reason::OperatorWalk => write!(f, "operator: walk"),
            Reason::OperatorStop => write!(f, "operator: stop"),
            Reason::OperatorReset => write!(f, "operator: reset"),
            Reason::StaleJoints { age_s } => write!(f, "joint states stale ({age_s:.3} s old)"),
            Reason::StaleImu { age_s } => write!(f, "IMU stale ({age_s:.3} s old)"),
            Reason::StaleEstop { age_s } => {
                write!(
                    f,
                    "e-stop relay silent ({age_s:.3} s since its last sample)"
                )
            }
            Reason::InvalidInput { detail } => write!(f, "invalid input: {detail}"),
            Reason::Fall {
                tilt_rad,
                max_tilt_rad,
            } => {
                write!(f, "fall: tilt {tilt_rad:.3} rad > {max_tilt_rad:.3} rad")
            }
            Reason::BaseTooLow {
                height_m,
                min_height_m,
            } => {
                write!(f, "fall: base height {height_m:.3} m < {min_height_m:.3} m")
            }
            Reason::NonFiniteTarget => write!(f, "non-finite target computed"),
            Reason::EmergencyStop => write!(f, "emergency stop engaged"),
        }
    }
}

/// One mode change, at controller time `at` (s).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transition {
    pub from: Mode,
    pub to: Mode,
    pub reason: Reason,
    pub at: f64,
}

impl std::fmt::Display for Transition {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} → {} at t={:.3} s: {}",
            self.from, self.to, self.at, self.reason
        )
    }
}

/// The mode state machine: the mode, since when, and every rule that changes it. The
/// controller supplies the facts (faults, fall checks, the targets' guard) in tick order, and
/// the operator's requests and the e-stop's samples as they arrive.
#[derive(Debug, Clone, Default)]
pub struct ModeMachine {
    mode: Mode,
    since: f64,
    /// A `walk` received since the latest `reset` and the latest DAMPING, not used yet.
    walk_requested: bool,
    last: Option<Transition>,
    count: u64,
    /// STANDING began at the default pose: no ramp, only the settle time.
    ramp_skipped: bool,
    /// The e-stop's latest sample (true = engaged).
    estop: bool,
    /// What the requests and e-stop samples since the last tick ask of the next one, folded
    /// in their order: enter DAMPING (for this reason), and then leave it by `reset`.
    pending_damp: Option<Reason>,
    pending_reset: bool,
    /// An engaged e-stop sample arrived since the last tick.
    estop_edge: bool,
    /// DAMPING was entered once: `auto_walk` acts on the first start-up only, never after a
    /// stop, an e-stop or a fault (a reset never starts motion by itself).
    auto_walk_spent: bool,
}

impl ModeMachine {
    pub fn new() -> ModeMachine {
        ModeMachine::default()
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Controller time of the last transition (s).
    pub fn since(&self) -> f64 {
        self.since
    }

    pub fn last_transition(&self) -> Option<&Transition> {
        self.last.as_ref()
    }

    /// Transitions so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    fn go(&mut self, to: Mode, reason: Reason, now: f64, out: &mut Vec<Transition>) {
        let t = Transition {
            from: self.mode,
            to,
            reason,
            at: now,
        };
        self.mode = to;
        self.since = now;
        self.ramp_skipped = false;
        if to == Mode::Damping {
            // entering DAMPING forgets every pending request, and `auto_walk` for good
            self.walk_requested = false;
            self.auto_walk_spent = true;
        }
        self.count += 1;
        self.last = Some(t.clone());
        out.push(t);
    }

    /// The e-stop's latest sample.
    pub fn estop(&self) -> bool {
        self.estop
    }

    /// A `walk` is remembered (received since the latest `reset` and DAMPING, not used yet).
    pub fn walk_requested(&self) -> bool {
        self.walk_requested
    }

    /// The mode the requests and e-stop samples received since the last tick lead to: the
    /// next tick starts from it.
    pub fn pending_mode(&self) -> Mode {
        if self.pending_reset {
            Mode::Waiting
        } else if self.pending_damp.is_some() {
            Mode::Damping
        } else {
            self.mode
        }
    }

    /// An engaged e-stop sample awaits the next tick, which will damp (the real-time loop
    /// ticks at once for it).
    pub fn estop_pending(&self) -> bool {
        self.estop_edge && self.mode != Mode::Damping
    }

    fn damp_pending(&mut self, reason: Reason) {
        self.pending_damp = Some(reason);
        self.pending_reset = false;
        self.walk_requested = false;
    }

    /// An operator request, as it arrives, from the mode the requests before it lead to
    /// ([`ModeMachine::pending_mode`]): `stop` damps; `reset` leaves DAMPING (refused while the
    /// e-stop is engaged) and forgets a remembered `walk` in any mode; `walk` is remembered
    /// until STANDING can use it, and refused in DAMPING or while the e-stop is engaged. The
    /// mode changes at the next tick ([`ModeMachine::apply_pending`]).
    pub fn request(&mut self, op: Operator) -> Request {
        let damping = self.pending_mode() == Mode::Damping;
        match op {
            Operator::Stop if damping => Request::NoEffect,
            Operator::Stop => {
                self.damp_pending(Reason::OperatorStop);
                Request::Accepted
            }
            Operator::Reset => {
                self.walk_requested = false;
                if !damping {
                    Request::NoEffect
                } else if self.estop {
                    Request::Refused(Refusal::EstopEngaged)
                } else {
                    self.pending_reset = true;
                    Request::Accepted
                }
            }
            Operator::Walk if self.estop => Request::Refused(Refusal::EstopEngaged),
            Operator::Walk if damping => Request::Refused(Refusal::Damping),
            Operator::Walk if self.pending_mode() == Mode::Walking => Request::NoEffect,
            Operator::Walk => {
                self.walk_requested = true;
                Request::Accepted
            }
        }
    }

    /// An e-stop sample, as it arrives: engaged damps from any mode at the next tick, latched
    /// however soon a release follows; while it stays engaged `walk` and `reset` are refused.
    /// Returns whether the level changed.
    pub fn estop_sample(&mut self, engaged: bool) -> bool {
        let changed = engaged != self.estop;
        self.estop = engaged;
        self.estop_edge |= engaged;
        if engaged && self.pending_mode() != Mode::Damping {
            self.damp_pending(Reason::EmergencyStop);
        }
        changed
    }

    /// First in a tick: what the requests and e-stop samples since the last tick asked for,
    /// in their order: DAMPING, then `reset` (DAMPING → WAITING). A `walk` received after that
    /// `reset` stays remembered.
    pub fn apply_pending(&mut self, now: f64, out: &mut Vec<Transition>) {
        let walk = self.walk_requested;
        self.estop_edge = false;
        if let Some(reason) = self.pending_damp.take() {
            if self.mode != Mode::Damping {
                self.go(Mode::Damping, reason, now, out);
            }
        }
        if self.estop && self.mode != Mode::Damping {
            self.go(Mode::Damping, Reason::EmergencyStop, now, out);
        }
        if std::mem::take(&mut self.pending_reset) && self.mode == Mode::Damping && !self.estop {
            self.go(Mode::Waiting, Reason::OperatorReset, now, out);
        }
        self.walk_requested = walk && self.mode != Mode::Damping;
    }

    /// An e-stop sample applied at once, as first in a tick ([`ModeMachine::estop_sample`],
    /// then [`ModeMachine::apply_pending`]).
    pub fn emergency_stop(&mut self, engaged: bool, now: f64, out: &mut Vec<Transition>) {
        self.estop_sample(engaged);
        self.apply_pending(now, out);
    }

    /// An operator request applied at once, as first in a tick ([`ModeMachine::request`], then
    /// [`ModeMachine::apply_pending`]).
    pub fn operator(&mut self, op: Option<Operator>, now: f64, out: &mut Vec<Transition>) {
        if let Some(op) = op {
            self.request(op);
        }
        self.apply_pending(now, out);
    }

    /// The sensors' verdict: WAITING → STANDING when there is no `fault` (true: the ramp
    /// starts from the measured pose now); STANDING or WALKING → DAMPING on a `fault` or a
    /// `fall`, in the same tick.
    pub fn sensors(
        &mut self,
        fault: Option<Reason>,
        fall: Option<Reason>,
        now: f64,
        out: &mut Vec<Transition>,
    ) -> bool {
        let stand = self.mode == Mode::Waiting && fault.is_none();
        if stand {
            self.go(Mode::Standing, Reason::SensorsReady, now, out);
        }
        if matches!(self.mode, Mode::Standing | Mode::Walking) {
            if let Some(r) = fault.or(fall) {
                self.go(Mode::Damping, r, now, out);
            }
        }
        stand
    }

    /// The STANDING just begun needs no ramp: the robot is at the default pose already.
    pub fn skip_ramp(&mut self) {
        if self.mode == Mode::Standing {
            self.ramp_skipped = true;
        }
    }

    /// STANDING → WALKING once the ramp is done: at an operator `walk`, or by itself after the
    /// settle time with `auto_walk` on the first start-up (before any DAMPING). True when
    /// walking begins (gait tick 0, last action 0).
    pub fn stand(&mut self, p: &SafetyParams, now: f64, out: &mut Vec<Transition>) -> bool {
        if self.mode != Mode::Standing {
            return false;
        }
        // The epsilon absorbs float time accumulated by the caller.
        let elapsed = now - self.since + 1e-9;
        let ramp_s = if self.ramp_skipped {
            0.0
        } else {
            p.stand_ramp_s
        };
        let ramp_done = elapsed >= ramp_s;
        let reason = if ramp_done && self.walk_requested {
            Reason::OperatorWalk
        } else if ramp_done && self.auto_walk_armed(p) && elapsed >= ramp_s + p.stand_settle_s {
            Reason::StandComplete
        } else {
            return false;
        };
        self.walk_requested = false;
        self.go(Mode::Walking, reason, now, out);
        true
    }

    /// `auto_walk` may still start WALKING by itself: it is on, and no DAMPING happened yet.
    pub fn auto_walk_armed(&self, p: &SafetyParams) -> bool {
        p.auto_walk && !self.auto_walk_spent
    }

    /// A computed target was not finite: DAMPING, unless already there.
    pub fn non_finite_target(&mut self, now: f64, out: &mut Vec<Transition>) {
        if self.mode != Mode::Damping {
            self.go(Mode::Damping, Reason::NonFiniteTarget, now, out);
        }
    }
}

/// Tunables (node parameters, named as the parameters are).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SafetyParams {
    /// Joint or IMU data older than this (s) is stale.
    pub sensor_timeout_s: f64,
    /// Duration of the STANDING ramp (s).
    pub stand_ramp_s: f64,
    /// Extra time holding the default pose after the ramp before walking (s).
    pub stand_settle_s: f64,
    /// At STANDING's start every joint within this of the default pose (rad): no ramp from a
    /// noisy sample of a pose the robot already holds; 0 = always ramp (even from a pose
    /// exactly at the default).
    pub stand_snap_rad: f64,
    /// Go from STANDING to WALKING by itself on the first start-up (otherwise, and after any
    /// DAMPING, wait for an operator `walk`).
    pub auto_walk: bool,
    /// Tilt beyond this is a fall (rad).
    pub max_tilt_rad: f64,
    /// Base height below this is a fall (m), when a height source is configured.
    pub min_base_height_m: f64,
    pub damping: DampingBehavior,
}

impl SafetyParams {
    /// STANDING skips its ramp from a measured pose at most `max_off_rad` from the default on
    /// every joint: only within `stand_snap_rad`, and never when that is 0 (issue 23.3).
    pub fn snaps(&self, max_off_rad: f64) -> bool {
        self.stand_snap_rad > 0.0 && max_off_rad <= self.stand_snap_rad
    }

    /// The node's defaults; the fall thresholds negative: "take the contract's hints"
    /// ([`SafetyParams::from_contract`]).
    pub const NODE_DEFAULTS: SafetyParams = SafetyParams {
        sensor_timeout_s: 0.1,
        stand_ramp_s: 2.0,
        stand_settle_s: 0.5,
        stand_snap_rad: 0.05,
        auto_walk: true,
        max_tilt_rad: -1.0,
        min_base_height_m: -1.0,
        damping: DampingBehavior::Soften,
    };

    /// The defaults, with the fall thresholds from the contract's `safety_hints` (0.8 rad and
    /// 0.7 m without).
    pub fn from_contract(c: &Contract) -> SafetyParams {
        let hints = c.safety_hints;
        SafetyParams {
            max_tilt_rad: hints.map_or(0.8, |h| h.max_tilt_rad),
            min_base_height_m: hints.map_or(0.7, |h| h.min_base_height_m),
            ..SafetyParams::NODE_DEFAULTS
        }
    }
}

/// `clamp(default + action_scale · a, lower, upper)` per joint (the contract's `action.target`).
pub fn action_to_targets(c: &Contract, action: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; c.joints.len()];
    action_to_targets_into(c, action.iter().copied(), &mut out);
    out
}

/// As [`action_to_targets`], into a buffer.
pub fn action_to_targets_into(c: &Contract, action: impl Iterator<Item = f64>, out: &mut [f64]) {
    for ((o, j), a) in out.iter_mut().zip(&c.joints).zip(action) {
        *o = (j.default + j.action_scale * a).clamp(j.lower, j.upper);
    }
}

/// Clamp targets into the joint limits. Returns `false` (leaving `targets` untouched) when any
/// is not finite, so the caller can fall back to a safe pose.
pub fn clamp_targets(c: &Contract, targets: &mut [f64]) -> bool {
    if targets.len() != c.joints.len() || targets.iter().any(|t| !t.is_finite()) {
        return false;
    }
    for (t, j) in targets.iter_mut().zip(&c.joints) {
        *t = t.clamp(j.lower, j.upper);
    }
    true
}

/// Smoothstep `3s² − 2s³` of the ramp fraction, for a ramp with zero velocity at both ends.
pub fn ramp_fraction(elapsed_s: f64, ramp_s: f64) -> f64 {
    if ramp_s.is_nan() || ramp_s <= 0.0 {
        return 1.0;
    }
    let s = (elapsed_s / ramp_s).clamp(0.0, 1.0);
    s * s * (3.0 - 2.0 * s)
}

/// `from + (to − from) · s` per joint.
pub fn interpolate(from: &[f64], to: &[f64], s: f64, out: &mut [f64]) {
    for ((o, a), b) in out.iter_mut().zip(from).zip(to) {
        *o = a + (b - a) * s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::synthetic_contract;

    #[test]
    fn targets_are_default_plus_scaled_action_clamped() {
        let c = synthetic_contract();
        let zero = action_to_targets(&c, &[0.0; 12]);
        for (t, j) in zero.iter().zip(&c.joints) {
            assert_eq!(*t, j.default);
        }
        let half = action_to_targets(&c, &[0.5; 12]);
        for (t, j) in half.iter().zip(&c.joints) {
            assert!((t - (j.default + 0.5 * j.action_scale).min(j.upper)).abs() < 1e-12);
        }
        // knee (index 3): default 0.9, scale 0.6, a = -1 → 0.3; hip yaw a = ±1 → ±0.25 inside limits.
        let t = action_to_targets(&c, &[-1.0; 12]);
        assert!((t[3] - 0.3).abs() < 1e-12);
        // a large action saturates at the limits
        let t = action_to_targets(&c, &[1e6; 12]);
        for (t, j) in t.iter().zip(&c.joints) {
            assert_eq!(*t, j.upper);
        }
        let t = action_to_targets(&c, &[-1e6; 12]);
        for (t, j) in t.iter().zip(&c.joints) {
            assert_eq!(*t, j.lower);
        }
    }

    #[test]
    fn clamp_rejects_non_finite() {
        let c = synthetic_contract();
        let mut t = vec![10.0; 12];
        assert!(clamp_targets(&c, &mut t));
        for (t, j) in t.iter().zip(&c.joints) {
            assert_eq!(*t, j.upper);
        }
        let mut t = vec![0.0; 12];
        t[7] = f64::NAN;
        assert!(!clamp_targets(&c, &mut t));
        let mut t = vec![0.0; 11];
        assert!(!clamp_targets(&c, &mut t));
    }

    #[test]
    fn ramp_is_smooth_and_bounded() {
        assert_eq!(ramp_fraction(-1.0, 2.0), 0.0);
        assert_eq!(ramp_fraction(0.0, 2.0), 0.0);
        assert_eq!(ramp_fraction(1.0, 2.0), 0.5);
        assert_eq!(ramp_fraction(2.0, 2.0), 1.0);
        assert_eq!(ramp_fraction(5.0, 2.0), 1.0);
        assert_eq!(ramp_fraction(0.1, 0.0), 1.0);
        assert_eq!(ramp_fraction(0.1, f64::NAN), 1.0);
        let mut prev = 0.0;
        for i in 0..=100 {
            let s = ramp_fraction(i as f64 * 0.02, 2.0);
            assert!(s >= prev);
            prev = s;
        }
        let mut out = [0.0; 2];
        interpolate(&[0.0, 1.0], &[1.0, -1.0], 0.25, &mut out);
        assert_eq!(out, [0.25, 0.5]);
    }

    #[test]
    fn operator_parsing() {
        assert_eq!("walk".parse::<Operator>(), Ok(Operator::Walk));
        assert_eq!(" STOP\n".parse::<Operator>(), Ok(Operator::Stop));
        assert_eq!("reset".parse::<Operator>(), Ok(Operator::Reset));
        assert!("jump".parse::<Operator>().is_err());
        assert_eq!("Reset".parse::<Operator>(), Ok(Operator::Reset));
    }

    #[test]
    fn unknown_operator_requests_are_shown_bounded() {
        let e = "jump".parse::<Operator>().unwrap_err();
        assert_eq!(
            e,
            "unknown operator request \"jump\"; expected walk, stop or reset"
        );
        let big = "abc".repeat(1 << 20);
        let e = format!(" {big}\n").parse::<Operator>().unwrap_err();
        assert!(e.starts_with("unknown operator request \"abcabc"), "{e}");
        assert!(e.contains("…\" (3145728 bytes)"), "{e}");
        assert!(e.len() < 200, "{} bytes", e.len());
    }

    #[test]
    fn reasons_read_well() {
        let t = Transition {
            from: Mode::Walking,
            to: Mode::Damping,
            reason: Reason::Fall {
                tilt_rad: 0.9,
                max_tilt_rad: 0.8,
            },
            at: 1.5,
        };
        assert_eq!(
            t.to_string(),
            "WALKING → DAMPING at t=1.500 s: fall: tilt 0.900 rad > 0.800 rad"
        );
        let j = serde_json::to_value(&t).unwrap();
        assert_eq!(j["to"], "DAMPING");
        assert_eq!(j["reason"]["kind"], "fall");
    }

    fn machine_in(mode: Mode) -> (ModeMachine, Vec<Transition>) {
        let mut m = ModeMachine::new();
        let mut out = Vec::new();
        let p = params();
        if mode != Mode::Waiting {
            assert!(m.sensors(None, None, 0.0, &mut out));
        }
        if mode == Mode::Walking {
            assert!(m.stand(&p, 1.0, &mut out));
        }
        if mode == Mode::Damping {
            m.operator(Some(Operator::Stop), 0.5, &mut out);
        }
        assert_eq!(m.mode(), mode);
        (m, Vec::new())
    }

    fn params() -> SafetyParams {
        SafetyParams {
            stand_ramp_s: 0.5,
            stand_settle_s: 0.25,
            stand_snap_rad: 0.0,
            ..SafetyParams::from_contract(&synthetic_contract())
        }
    }

    #[test]
    fn machine_stands_when_sensors_are_ready_and_damps_on_a_fault_or_fall() {
        let (mut m, mut out) = machine_in(Mode::Waiting);
        let stale = Reason::StaleImu { age_s: 1.0 };
        assert!(!m.sensors(Some(stale.clone()), None, 0.1, &mut out));
        assert_eq!(
            (m.mode(), out.len()),
            (Mode::Waiting, 0),
            "a fault keeps WAITING"
        );
        let fall = Reason::Fall {
            tilt_rad: 1.0,
            max_tilt_rad: 0.8,
        };
        // no fault but a fall: STANDING and DAMPING in the same tick
        assert!(m.sensors(None, Some(fall.clone()), 0.2, &mut out));
        assert_eq!(m.mode(), Mode::Damping);
        assert_eq!(out.len(), 2);
        assert_eq!(out[1].reason, fall);
        assert_eq!((m.since(), m.count()), (0.2, 2));
        let (mut m, mut out) = machine_in(Mode::Walking);
        assert!(!m.sensors(Some(stale.clone()), None, 2.0, &mut out));
        assert_eq!(m.last_transition().unwrap().reason, stale);
        assert_eq!(m.mode(), Mode::Damping);
    }

    #[test]
    fn machine_walks_after_the_ramp_and_settle_or_on_request() {
        let p = params();
        let (mut m, mut out) = machine_in(Mode::Standing);
        assert!(!m.stand(&p, 0.7, &mut out), "ramp done, settling");
        assert!(m.stand(&p, 0.75, &mut out));
        assert_eq!(out[0].reason, Reason::StandComplete);
        let manual = SafetyParams {
            auto_walk: false,
            ..p
        };
        let (mut m, mut out) = machine_in(Mode::Standing);
        assert!(!m.stand(&manual, 5.0, &mut out), "waits for the operator");
        m.operator(Some(Operator::Walk), 5.0, &mut out);
        assert!(out.is_empty(), "a walk request is no transition");
        assert!(m.stand(&manual, 5.0, &mut out));
        assert_eq!(out[0].reason, Reason::OperatorWalk);
        // a request is used once
        let (mut m, mut out) = machine_in(Mode::Standing);
        m.operator(Some(Operator::Walk), 0.1, &mut out);
        assert!(
            !m.stand(&manual, 0.2, &mut out),
            "not before the ramp is done"
        );
        assert!(m.stand(&manual, 0.5, &mut out));
        m.operator(Some(Operator::Stop), 0.6, &mut out);
        m.operator(Some(Operator::Reset), 0.7, &mut out);
        assert!(m.sensors(None, None, 0.8, &mut out));
        assert!(!m.stand(&manual, 9.0, &mut out), "the old request was used");
    }

    #[test]
    fn intent_does_not_outlive_a_stop() {
        let manual = SafetyParams {
            auto_walk: false,
            ..params()
        };
        // walk in DAMPING (after stop): refused; after reset the robot stands and waits
        let (mut m, mut out) = machine_in(Mode::Damping);
        assert_eq!(
            m.request(Operator::Walk),
            Request::Refused(Refusal::Damping)
        );
        assert_eq!(m.request(Operator::Reset), Request::Accepted);
        m.apply_pending(1.0, &mut out);
        assert!(m.sensors(None, None, 1.0, &mut out));
        assert!(
            !m.stand(&manual, 9.0, &mut out),
            "nobody asked to walk since the reset"
        );
        // walk while the e-stop is engaged: refused, also once released
        let (mut m, mut out) = machine_in(Mode::Standing);
        m.estop_sample(true);
        assert_eq!(
            m.request(Operator::Walk),
            Request::Refused(Refusal::EstopEngaged)
        );
        assert_eq!(
            m.request(Operator::Reset),
            Request::Refused(Refusal::EstopEngaged)
        );
        m.estop_sample(false);
        assert_eq!(
            m.request(Operator::Walk),
            Request::Refused(Refusal::Damping)
        );
        m.apply_pending(1.0, &mut out);
        assert_eq!(m.mode(), Mode::Damping);
        // a walk remembered in STANDING is forgotten by a fault's DAMPING, and by a reset
        let (mut m, mut out) = machine_in(Mode::Standing);
        m.request(Operator::Walk);
        m.sensors(Some(Reason::StaleImu { age_s: 1.0 }), None, 0.1, &mut out);
        assert!(!m.walk_requested());
        let (mut m, _) = machine_in(Mode::Standing);
        m.request(Operator::Walk);
        assert_eq!(m.request(Operator::Reset), Request::NoEffect);
        assert!(!m.walk_requested());
        // stop, reset, walk before one tick: the walk came after the reset and counts
        let (mut m, mut out) = machine_in(Mode::Walking);
        m.request(Operator::Stop);
        m.request(Operator::Reset);
        assert_eq!(m.request(Operator::Walk), Request::Accepted);
        m.apply_pending(2.0, &mut out);
        let to: Vec<Mode> = out.iter().map(|t| t.to).collect();
        assert_eq!(to, [Mode::Damping, Mode::Waiting]);
        assert!(m.walk_requested());
    }

    #[test]
    fn an_estop_pulse_between_ticks_latches() {
        let (mut m, mut out) = machine_in(Mode::Walking);
        assert!(m.estop_sample(true));
        assert!(m.estop_pending());
        assert!(m.estop_sample(false));
        assert_eq!(m.pending_mode(), Mode::Damping);
        m.apply_pending(1.0, &mut out);
        assert_eq!((m.mode(), out.len()), (Mode::Damping, 1));
        assert_eq!(out[0].reason, Reason::EmergencyStop);
        assert!(!m.estop_pending());
        // released: a reset leaves, as after `stop`
        m.request(Operator::Reset);
        m.apply_pending(1.1, &mut out);
        assert_eq!(m.mode(), Mode::Waiting);
    }

    #[test]
    fn snap_zero_always_ramps() {
        let p = SafetyParams {
            stand_snap_rad: 0.0,
            ..params()
        };
        assert!(!p.snaps(0.0), "0: ramp even from the default pose exactly");
        let p = SafetyParams {
            stand_snap_rad: 0.05,
            ..p
        };
        assert!(p.snaps(0.0) && p.snaps(0.05) && !p.snaps(0.051));
    }

    #[test]
    fn machine_stop_latches_until_reset() {
        let (mut m, mut out) = machine_in(Mode::Walking);
        m.operator(Some(Operator::Reset), 1.0, &mut out);
        assert!(out.is_empty(), "reset only leaves DAMPING");
        m.operator(Some(Operator::Stop), 1.0, &mut out);
        m.operator(Some(Operator::Stop), 1.1, &mut out);
        assert_eq!(out.len(), 1, "stop in DAMPING does nothing");
        assert!(!m.sensors(None, None, 1.2, &mut out), "DAMPING latches");
        m.non_finite_target(1.3, &mut out);
        assert_eq!(out.len(), 1);
        m.operator(Some(Operator::Reset), 1.4, &mut out);
        assert_eq!(m.mode(), Mode::Waiting);
        let (mut m, mut out) = machine_in(Mode::Standing);
        m.non_finite_target(0.1, &mut out);
        assert_eq!(out[0].reason, Reason::NonFiniteTarget);
        assert_eq!(m.mode(), Mode::Damping);
    }
}
