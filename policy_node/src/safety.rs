//! Safety: the mode state machine (DESIGN §6) and the guards every published target passes.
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
//! Every target leaving the node is finite and inside the contract's `[lower, upper]`.

use crate::contract::Contract;
use serde::Serialize;

/// The controller's mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum Mode {
    /// No fresh, valid sensor data yet; nothing is commanded.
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
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "walk" | "start" => Ok(Operator::Walk),
            "stop" | "damp" => Ok(Operator::Stop),
            "reset" => Ok(Operator::Reset),
            other => Err(format!(
                "unknown operator request {other:?} (walk, stop, reset)"
            )),
        }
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
    StaleJoints { age_s: f64 },
    StaleImu { age_s: f64 },
    InvalidInput { detail: String },
    Fall { tilt_rad: f64, max_tilt_rad: f64 },
    BaseTooLow { height_m: f64, min_height_m: f64 },
    NonFiniteTarget,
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

/// Tunables (node parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyParams {
    /// Joint or IMU data older than this (s) is stale.
    pub sensor_timeout_s: f64,
    /// Duration of the STANDING ramp (s).
    pub stand_ramp_s: f64,
    /// Extra time holding the default pose after the ramp before walking (s).
    pub stand_settle_s: f64,
    /// Go from STANDING to WALKING by itself (otherwise wait for an operator `walk`).
    pub auto_walk: bool,
    /// Tilt beyond this is a fall (rad).
    pub max_tilt_rad: f64,
    /// Base height below this is a fall (m), when a height source is configured.
    pub min_base_height_m: f64,
    pub damping: DampingBehavior,
}

impl SafetyParams {
    /// Defaults, with the fall thresholds taken from the contract's `safety_hints` when present.
    pub fn from_contract(c: &Contract) -> SafetyParams {
        let hints = c.safety_hints;
        SafetyParams {
            sensor_timeout_s: 0.1,
            stand_ramp_s: 2.0,
            stand_settle_s: 0.5,
            auto_walk: true,
            max_tilt_rad: hints.map_or(0.8, |h| h.max_tilt_rad),
            min_base_height_m: hints.map_or(0.7, |h| h.min_base_height_m),
            damping: DampingBehavior::Soften,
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
}
