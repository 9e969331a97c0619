//! The start-up check of the configured IMU mount against gravity (DESIGN §11, issue 24).
//!
//! Standing still on both soles, flat on a level floor, gravity in `base_link` is known from
//! the legs alone: `R_base_sole · (0, 0, -1)`, the soles' orientations in the base from the
//! MJCF's forward kinematics of the measured joint angles (`kinematics.rs`). The IMU gives it
//! too, through the configured `imu_mount`: `g = R_mount · g_imu`. A mount configured wrong by
//! a few degrees tilts one against the other by as much; gravity cannot show a rotation about
//! itself, so only roll and pitch are seen.
//!
//! Once STANDING's ramp is done the check averages both over `imu_mount_check_window_s` of
//! samples (paused while the excitation plays), then decides:
//!
//! * `check` (the default): error within `imu_mount_check_limit_deg` passes; beyond it the
//!   node warns and refuses `walk` for as long as it stands (a `walk` received earlier waits
//!   for the verdict and is never used);
//! * `apply`: the mount is corrected by the rotation taking measured onto predicted gravity
//!   (roll and pitch; yaw unchanged), up to [`MAX_APPLY_DEG`]; beyond that it fails as `check`;
//! * `off`: nothing is checked.
//!
//! Both soles must agree (their predicted gravity within [`MAX_SOLE_MISMATCH_DEG`]): otherwise
//! the feet are not both flat, nothing can be concluded and `walk` is refused as a failure is.
//! Every new STANDING checks again. Pure: the controller feeds samples and reads the verdict.

use crate::core::kinematics::{Chain, KinematicsError};
use crate::core::mjcf::BodyTree;
use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

/// Both soles' predicted gravity may differ by at most this (deg): otherwise they are not both
/// flat on one plane.
pub const MAX_SOLE_MISMATCH_DEG: f64 = 1.0;
/// `apply` corrects at most this much (deg); a larger error is not a calibration error.
pub const MAX_APPLY_DEG: f64 = 10.0;

/// The `imu_mount_check` parameter.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CheckMode {
    Off,
    #[default]
    Check,
    Apply,
}

impl std::str::FromStr for CheckMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim().to_ascii_lowercase().as_str() {
            "off" => Ok(CheckMode::Off),
            "check" => Ok(CheckMode::Check),
            "apply" => Ok(CheckMode::Apply),
            _ => Err(format!(
                "imu_mount_check: expected check, apply or off, found {s:?}"
            )),
        }
    }
}

/// The `imu_mount_check*` parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CheckParams {
    pub mode: CheckMode,
    /// Largest mount error `check` accepts (rad).
    pub limit_rad: f64,
    /// Samples are averaged over this long (s of STANDING after the ramp).
    pub window_s: f64,
}

impl Default for CheckParams {
    fn default() -> Self {
        CheckParams {
            mode: CheckMode::Check,
            limit_rad: 2f64.to_radians(),
            window_s: 0.5,
        }
    }
}

impl CheckParams {
    pub fn check(&self) -> Result<(), String> {
        if !(self.limit_rad.is_finite()
            && self.limit_rad > 0.0
            && self.limit_rad < MAX_APPLY_DEG.to_radians())
        {
            return Err(format!(
                "imu_mount_check_limit_deg must be in (0, {MAX_APPLY_DEG}), found {}",
                self.limit_rad.to_degrees()
            ));
        }
        if !(self.window_s.is_finite() && self.window_s > 0.0 && self.window_s <= 10.0) {
            return Err(format!(
                "imu_mount_check_window_s must be in (0, 10], found {}",
                self.window_s
            ));
        }
        Ok(())
    }
}

/// The soles' kinematics from `base_link`.
#[derive(Debug, Clone, PartialEq)]
pub struct Soles {
    left: Chain,
    right: Chain,
}

impl Soles {
    /// Chains `base_link` → sites `left_sole`, `right_sole` of the MJCF; `joints` in policy
    /// order (the angles' order).
    pub fn from_tree(tree: &BodyTree, joints: &[String]) -> Result<Soles, KinematicsError> {
        Ok(Soles {
            left: Chain::new(tree, "base_link", "left_sole", joints)?,
            right: Chain::new(tree, "base_link", "right_sole", joints)?,
        })
    }

    /// Gravity's direction in `base_link` predicted by each sole lying flat on a level floor.
    pub fn gravity(&self, q: &[f64]) -> (Vector3<f64>, Vector3<f64>) {
        let down = Vector3::new(0.0, 0.0, -1.0);
        (
            self.left.orientation(q) * down,
            self.right.orientation(q) * down,
        )
    }
}

/// What the check concluded.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "verdict", rename_all = "snake_case")]
pub enum Verdict {
    /// Within the limit.
    Pass { error_deg: f64 },
    /// Beyond the limit (`check`), or beyond [`MAX_APPLY_DEG`] (`apply`): `walk` refused.
    Fail { error_deg: f64, limit_deg: f64 },
    /// `apply`: corrected by `error_deg`; the new mount's roll, pitch, yaw (rad).
    Applied {
        error_deg: f64,
        corrected_rpy_rad: [f64; 3],
    },
    /// The soles did not agree: not both flat. `walk` refused.
    SolesNotFlat { mismatch_deg: f64 },
}

impl Verdict {
    /// May the robot walk after this verdict?
    pub fn allows_walk(&self) -> bool {
        matches!(self, Verdict::Pass { .. } | Verdict::Applied { .. })
    }
}

/// The running check (one per controller).
#[derive(Debug, Clone)]
pub struct MountCheck {
    params: CheckParams,
    soles: Soles,
    sum_meas: Vector3<f64>,
    sum_pred: Vector3<f64>,
    worst_mismatch: f64,
    n: u64,
    first: Option<f64>,
    verdict: Option<Verdict>,
    checks: u64,
}

/// `/policy/state`'s `imu_mount_check` object.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CheckStatus {
    pub mode: CheckMode,
    pub limit_deg: f64,
    /// `null` while it has not decided.
    pub result: Option<Verdict>,
    pub samples: u64,
    /// Verdicts so far (one per STANDING).
    pub checks: u64,
}

impl MountCheck {
    pub fn new(params: CheckParams, soles: Soles) -> MountCheck {
        MountCheck {
            params,
            soles,
            sum_meas: Vector3::zeros(),
            sum_pred: Vector3::zeros(),
            worst_mismatch: 0.0,
            n: 0,
            first: None,
            verdict: None,
            checks: 0,
        }
    }

    pub fn mode(&self) -> CheckMode {
        self.params.mode
    }

    /// A new STANDING: check again.
    pub fn restart(&mut self) {
        self.sum_meas = Vector3::zeros();
        self.sum_pred = Vector3::zeros();
        self.worst_mismatch = 0.0;
        self.n = 0;
        self.first = None;
        self.verdict = None;
    }

    pub fn verdict(&self) -> Option<&Verdict> {
        self.verdict.as_ref()
    }

    /// True while `walk` must wait (no verdict yet) or is refused (a verdict against it).
    pub fn holds_walk(&self) -> bool {
        self.params.mode != CheckMode::Off
            && !self.verdict.as_ref().is_some_and(Verdict::allows_walk)
    }

    /// A verdict against walking has been given (a `walk` now is refused, not kept).
    pub fn refuses_walk(&self) -> bool {
        self.params.mode != CheckMode::Off
            && self.verdict.as_ref().is_some_and(|v| !v.allows_walk())
    }

    /// One still sample at `now`: gravity measured in `base_link` (through the configured
    /// mount) and the joint angles (policy order). Returns the verdict when this sample gave
    /// it, with the corrected mount for `apply` (`mount` is the configured one).
    pub fn sample(
        &mut self,
        now: f64,
        measured: [f64; 3],
        q: &[f64],
        mount: &crate::core::imu_mount::ImuMount,
    ) -> Option<(Verdict, Option<crate::core::imu_mount::ImuMount>)> {
        if self.params.mode == CheckMode::Off || self.verdict.is_some() {
            return None;
        }
        let m = Vector3::from(measured);
        let m = m.try_normalize(1e-9)?;
        let (l, r) = self.soles.gravity(q);
        self.worst_mismatch = self.worst_mismatch.max(l.angle(&r));
        self.sum_meas += m;
        self.sum_pred += (l + r) * 0.5;
        self.n += 1;
        let first = *self.first.get_or_insert(now);
        // the window counts whole control periods: `now - first` reaches it on the sample
        // after `window_s` of them (plus float slack)
        if now - first + 1e-9 < self.params.window_s {
            return None;
        }
        let meas = self.sum_meas.normalize();
        let pred = self.sum_pred.normalize();
        let error = meas.angle(&pred);
        let limit = self.params.limit_rad;
        let mut corrected = None;
        let v = if self.worst_mismatch > MAX_SOLE_MISMATCH_DEG.to_radians() {
            Verdict::SolesNotFlat {
                mismatch_deg: self.worst_mismatch.to_degrees(),
            }
        } else if self.params.mode == CheckMode::Apply && error <= MAX_APPLY_DEG.to_radians() {
            // R' = R_delta · R_mount, R_delta the shortest rotation taking measured onto
            // predicted gravity (its axis is horizontal: roll and pitch)
            let delta = UnitQuaternion::rotation_between(&meas, &pred)
                .unwrap_or_else(UnitQuaternion::identity);
            let new = mount.pre_rotated(delta);
            let (r, p, y) = new.rotation().euler_angles();
            corrected = Some(new);
            Verdict::Applied {
                error_deg: error.to_degrees(),
                corrected_rpy_rad: [r, p, y],
            }
        } else if self.params.mode == CheckMode::Check && error <= limit {
            Verdict::Pass {
                error_deg: error.to_degrees(),
            }
        } else {
            Verdict::Fail {
                error_deg: error.to_degrees(),
                limit_deg: if self.params.mode == CheckMode::Apply {
                    MAX_APPLY_DEG
                } else {
                    limit.to_degrees()
                },
            }
        };
        self.verdict = Some(v.clone());
        self.checks += 1;
        Some((v, corrected))
    }

    pub fn status(&self) -> CheckStatus {
        CheckStatus {
            mode: self.params.mode,
            limit_deg: self.params.limit_rad.to_degrees(),
            result: self.verdict.clone(),
            samples: self.n,
            checks: self.checks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::imu::ImuSample;
    use crate::core::imu_mount::ImuMount;
    use crate::core::mjcf::body_tree;
    use crate::test_support::leg_joint_names;
    use msgs::builtin_interfaces::Time;

    const MODEL: &str = include_str!("../../../sim_bridge/sim_bridge/model/reemc.xml");

    fn soles() -> Soles {
        Soles::from_tree(&body_tree(MODEL, "reemc.xml").unwrap(), &leg_joint_names()).unwrap()
    }

    /// A standing pose: hips, knees and ankles bent as REEM-C stands, soles flat and level
    /// with each other (hip pitch + knee + ankle pitch = 0 on each leg).
    fn stand() -> [f64; 12] {
        let leg = [0.0, 0.0, -0.4, 0.8, -0.4, 0.0];
        let mut q = [0.0; 12];
        q[..6].copy_from_slice(&leg);
        q[6..].copy_from_slice(&leg);
        q
    }

    /// The base pitched by `pitch` (rad) with the soles flat: what gravity the legs predict,
    /// and what an IMU mounted `true_mount` reports, turned into the base with `configured`.
    fn measured(q: &[f64], true_mount: &ImuMount, configured: &ImuMount) -> [f64; 3] {
        let s = soles();
        let (l, _) = s.gravity(q);
        // the base orientation in the world whose projected gravity is `l`
        let q_base = UnitQuaternion::rotation_between(&Vector3::new(0.0, 0.0, -1.0), &l)
            .unwrap()
            .inverse();
        let qq = q_base.quaternion();
        let base = ImuSample {
            stamp: Time::ZERO,
            orientation: [qq.i, qq.j, qq.k, qq.w],
            gyro: [0.0; 3],
        };
        configured
            .to_base(true_mount.from_base(base))
            .projected_gravity()
    }

    fn run(
        c: &mut MountCheck,
        q: &[f64],
        g: [f64; 3],
        m: &ImuMount,
    ) -> (Verdict, Option<ImuMount>) {
        let mut t = 10.0;
        loop {
            if let Some(v) = c.sample(t, g, q, m) {
                return v;
            }
            assert!(c.holds_walk(), "no verdict yet: walk waits");
            t += 0.02;
            assert!(t < 20.0);
        }
    }

    fn params(mode: CheckMode) -> CheckParams {
        CheckParams {
            mode,
            ..CheckParams::default()
        }
    }

    #[test]
    fn standing_pose_soles_agree_and_predict_a_tilted_base() {
        let (l, r) = soles().gravity(&stand());
        assert!(l.angle(&r) < 1e-9);
        // the legs bent symmetrically keep the base upright
        assert!(l.angle(&Vector3::new(0.0, 0.0, -1.0)) < 1e-6, "{l}");
        // ankle pitch alone tilts the base's gravity by as much
        let mut q = stand();
        q[4] -= 0.05;
        q[10] -= 0.05;
        let (l, r) = soles().gravity(&q);
        assert!((l.angle(&Vector3::new(0.0, 0.0, -1.0)) - 0.05).abs() < 1e-6);
        assert!(l.angle(&r) < 1e-9);
    }

    #[test]
    fn right_mount_passes_wrong_mount_fails_and_holds_walk() {
        let mut q = stand();
        q[4] -= 0.03; // a base pitched a little, as a standing robot may be
        q[10] -= 0.03;
        let nominal = ImuMount::IDENTITY;
        let off = ImuMount::from_rpy(3f64.to_radians(), 0.0, 0.0);
        let mut c = MountCheck::new(params(CheckMode::Check), soles());
        let (v, new) = run(&mut c, &q, measured(&q, &nominal, &nominal), &nominal);
        assert!(
            matches!(v, Verdict::Pass { error_deg } if error_deg < 1e-6),
            "{v:?}"
        );
        assert!(new.is_none() && !c.holds_walk() && !c.refuses_walk());
        // an IMU mounted 3 deg off in roll, configured nominal
        c.restart();
        assert!(c.holds_walk(), "a new STANDING checks again");
        let (v, _) = run(&mut c, &q, measured(&q, &off, &nominal), &nominal);
        match v {
            Verdict::Fail {
                error_deg,
                limit_deg,
            } => {
                // 3 deg about x, seen from gravity pitched 1.7 deg: a hair under 3
                assert!((error_deg - 3.0).abs() < 0.01, "{error_deg}");
                assert!((limit_deg - 2.0).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        assert!(c.holds_walk() && c.refuses_walk());
        // configured right, the same IMU passes
        c.restart();
        let (v, _) = run(&mut c, &q, measured(&q, &off, &off), &off);
        assert!(v.allows_walk(), "{v:?}");
        let s = serde_json::to_value(c.status()).unwrap();
        assert_eq!(s["result"]["verdict"], "pass");
        assert_eq!(s["mode"], "check");
        assert_eq!(s["checks"], 3);
    }

    #[test]
    fn apply_corrects_roll_and_pitch() {
        let q = stand();
        let truth = ImuMount::from_rpy(2.5f64.to_radians(), -1.5f64.to_radians(), 0.0);
        let configured = ImuMount::IDENTITY;
        let mut c = MountCheck::new(params(CheckMode::Apply), soles());
        let (v, new) = run(&mut c, &q, measured(&q, &truth, &configured), &configured);
        assert!(matches!(v, Verdict::Applied { .. }), "{v:?}");
        assert!(!c.holds_walk());
        let new = new.unwrap();
        // through the corrected mount, the IMU now says what the legs say
        let g = measured(&q, &truth, &new);
        let (l, _) = soles().gravity(&q);
        assert!(Vector3::from(g).angle(&l) < 1e-9);
        // and the corrected mount is the true one in roll and pitch
        let (r, p, _) = new.rotation().euler_angles();
        assert!((r - 2.5f64.to_radians()).abs() < 2e-3, "{}", r.to_degrees());
        assert!((p + 1.5f64.to_radians()).abs() < 2e-3, "{}", p.to_degrees());
        // a huge error is no calibration error: not applied
        let upside = ImuMount::from_rpy(0.5, 0.0, 0.0);
        c.restart();
        let (v, new) = run(&mut c, &q, measured(&q, &upside, &configured), &configured);
        assert!(matches!(v, Verdict::Fail { .. }) && new.is_none(), "{v:?}");
    }

    #[test]
    fn soles_not_flat_refuse_and_off_does_nothing() {
        let mut q = stand();
        q[4] -= 0.05; // left ankle only: the soles disagree by ~3 deg
        let m = ImuMount::IDENTITY;
        let mut c = MountCheck::new(params(CheckMode::Check), soles());
        let (v, _) = run(&mut c, &q, [0.0, 0.0, -1.0], &m);
        assert!(matches!(v, Verdict::SolesNotFlat { .. }), "{v:?}");
        assert!(c.refuses_walk());
        let mut c = MountCheck::new(params(CheckMode::Off), soles());
        assert!(c.sample(0.0, [0.3, 0.0, -1.0], &q, &m).is_none());
        assert!(c.sample(5.0, [0.3, 0.0, -1.0], &q, &m).is_none());
        assert!(!c.holds_walk() && !c.refuses_walk() && c.verdict().is_none());
    }

    #[test]
    fn parameters_are_checked() {
        assert!(CheckParams::default().check().is_ok());
        let p = CheckParams {
            limit_rad: f64::NAN,
            ..CheckParams::default()
        };
        assert!(p.check().unwrap_err().contains("limit"));
        let p = CheckParams {
            window_s: 0.0,
            ..CheckParams::default()
        };
        assert!(p.check().unwrap_err().contains("window"));
        assert_eq!("Apply".parse::<CheckMode>(), Ok(CheckMode::Apply));
        assert!("maybe"
            .parse::<CheckMode>()
            .unwrap_err()
            .contains("check, apply or off"));
    }
}
