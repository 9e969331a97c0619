//! How the IMU is mounted in `base_link`, and its reading turned into the base frame.
//!
//! An IMU reports the orientation of *its own* frame in the world and the angular velocity in
//! its own frame. The policy wants the base's (`observation.projected_gravity`, `yaw_rate`,
//! both defined on `base_link`). With `R_m` the IMU frame's rotation in `base_link` (URDF
//! `imu_link` origin rpy; REEM-C's is (π, 0, 0)):
//!
//! * `q_base = q_imu ⊗ q_m⁻¹` (since `q_imu = q_base ⊗ q_m`);
//! * `ω_base = R_m · ω_imu`.
//!
//! PAL's hardware driver already reports `base_imu` in `base_link` (mount = identity); its
//! Gazebo IMU reports in `imu_link` (mount = (π, 0, 0)). Whichever a robot does, the parameter
//! says so and the node turns the reading into the base frame before anything else uses it.

use crate::core::imu::ImuSample;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Why a mount parameter cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MountError {
    #[error(
        "imu_mount: expected 3 values (roll, pitch, yaw in rad, URDF fixed-axis order) or 4 \
         (quaternion x, y, z, w), found {0}"
    )]
    Length(usize),
    #[error("imu_mount: {0:?} is not finite")]
    NonFinite(Vec<f64>),
    #[error("imu_mount: quaternion {0:?} is not a unit quaternion (norm {1})")]
    NotUnit(Vec<f64>, f64),
}

/// The IMU frame's rotation in `base_link`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuMount {
    /// `R_m`: maps IMU-frame vectors into `base_link`.
    q: UnitQuaternion<f64>,
}

impl Default for ImuMount {
    fn default() -> Self {
        ImuMount::IDENTITY
    }
}

impl ImuMount {
    /// The IMU reports in `base_link` itself.
    pub const IDENTITY: ImuMount = ImuMount {
        q: UnitQuaternion::new_unchecked(Quaternion::new(1.0, 0.0, 0.0, 0.0)),
    };

    /// URDF `rpy`: `R = Rz(yaw) · Ry(pitch) · Rx(roll)` (fixed axes, roll first).
    ///
    /// Components below 1e-15 are made 0: mounts are quarter turns, and `cos(π/2)` is 6e-17 in
    /// floating point; with exact zeros, (π, 0, 0) only permutes and negates components, so the
    /// transform is exact and a flipped IMU gives the very numbers of an unflipped one.
    pub fn from_rpy(roll: f64, pitch: f64, yaw: f64) -> ImuMount {
        let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw).into_inner();
        let snap = |v: f64| if v.abs() < 1e-15 { 0.0 } else { v };
        ImuMount {
            q: UnitQuaternion::from_quaternion(Quaternion::new(
                snap(q.w),
                snap(q.i),
                snap(q.j),
                snap(q.k),
            )),
        }
    }

    /// ROS order `[x, y, z, w]`; must be unit within 1e-6 (a parameter is typed, not measured).
    pub fn from_quaternion(xyzw: [f64; 4]) -> Result<ImuMount, MountError> {
        let [x, y, z, w] = xyzw;
        let n = (x * x + y * y + z * z + w * w).sqrt();
        if (n - 1.0).abs() > 1e-6 {
            return Err(MountError::NotUnit(xyzw.to_vec(), n));
        }
        Ok(ImuMount {
            q: UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
        })
    }

    /// The `imu_mount` parameter: `[roll, pitch, yaw]` or `[x, y, z, w]`; `[]` is identity.
    pub fn from_param(values: &[f64]) -> Result<ImuMount, MountError> {
        if values.iter().any(|v| !v.is_finite()) {
            return Err(MountError::NonFinite(values.to_vec()));
        }
        match *values {
            [] => Ok(ImuMount::IDENTITY),
            [r, p, y] => Ok(ImuMount::from_rpy(r, p, y)),
            [x, y, z, w] => ImuMount::from_quaternion([x, y, z, w]),
            _ => Err(MountError::Length(values.len())),
        }
    }

    /// `R_m` itself.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.q
    }

    /// The mount `delta · R_m`: a correction expressed in `base_link` (the IMU check's `apply`).
    pub fn pre_rotated(&self, delta: UnitQuaternion<f64>) -> ImuMount {
        ImuMount { q: delta * self.q }
    }

    pub fn is_identity(&self) -> bool {
        self.q.angle() == 0.0
    }

    /// `[x, y, z, w]` of `R_m`, for logs.
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        let q = self.q.quaternion();
        [q.i, q.j, q.k, q.w]
    }

    /// A reading in the IMU frame → the same reading for `base_link`. Exact (no
    /// renormalisation beyond nalgebra's) and the identity mount returns the input unchanged,
    /// so a robot whose IMU reports in `base_link` sees the same numbers as before.
    pub fn to_base(&self, s: ImuSample) -> ImuSample {
        if self.is_identity() {
            return s;
        }
        let [x, y, z, w] = s.orientation;
        let q_imu = UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z));
        let q_base = q_imu * self.q.inverse();
        let g = self.q * Vector3::new(s.gyro[0], s.gyro[1], s.gyro[2]);
        let q = q_base.quaternion();
        ImuSample {
            stamp: s.stamp,
            orientation: [q.i, q.j, q.k, q.w],
            gyro: [g.x, g.y, g.z],
        }
    }

    /// The inverse: what an IMU mounted so reports for a base state (the simulator's side;
    /// used by tests).
    pub fn from_base(&self, s: ImuSample) -> ImuSample {
        let inv = ImuMount {
            q: self.q.inverse(),
        };
        let [x, y, z, w] = s.orientation;
        let q_base = UnitQuaternion::new_unchecked(Quaternion::new(w, x, y, z));
        let q_imu = q_base * self.q;
        let g = inv.q * Vector3::new(s.gyro[0], s.gyro[1], s.gyro[2]);
        let q = q_imu.quaternion();
        ImuSample {
            stamp: s.stamp,
            orientation: [q.i, q.j, q.k, q.w],
            gyro: [g.x, g.y, g.z],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::imu::tilt_rad;
    use msgs::builtin_interfaces::Time;
    use std::f64::consts::{FRAC_PI_2, PI};

    fn sample(orientation: [f64; 4], gyro: [f64; 3]) -> ImuSample {
        ImuSample {
            stamp: Time::ZERO,
            orientation,
            gyro,
        }
    }

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    /// Quaternions q and -q are the same rotation.
    fn same_rotation(a: [f64; 4], b: [f64; 4]) -> bool {
        close(&a, &b, 1e-12) || close(&a, &b.map(|v| -v), 1e-12)
    }

    /// A base pose: pitched forward 0.2 rad, rolled 0.1, yawed 1.0; turning and rocking.
    fn base() -> ImuSample {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 1.0);
        let q = q.quaternion();
        sample([q.i, q.j, q.k, q.w], [0.3, -0.2, 0.45])
    }

    /// The site the bridge's IMU sensors sit on: in `base_link`, at its origin, with no
    /// rotation attribute, so the model's IMU reports in `base_link` and the mount is identity.
    #[test]
    fn mjcf_imu_site_is_base_link_unrotated() {
        let xml = include_str!("../../../sim_bridge/sim_bridge/model/reemc.xml");
        let body = xml
            .find("<body name=\"base_link\"")
            .expect("base_link body");
        let site_at = xml.find("<site name=\"imu\"").expect("imu site");
        assert!(site_at > body, "imu site inside base_link");
        // No child body opens between base_link and the site: the site is base_link's own.
        assert!(
            !xml[body + 1..site_at].contains("<body "),
            "site on base_link itself"
        );
        let site = &xml[site_at..site_at + xml[site_at..].find("/>").unwrap()];
        for rot in ["quat=", "euler=", "axisangle=", "xyaxes=", "zaxis="] {
            assert!(!site.contains(rot), "imu site is rotated ({rot}): {site}");
        }
        for sensor in ["framequat", "gyro"] {
            let s = xml
                .find(&format!("<{sensor} "))
                .map(|i| &xml[i..i + xml[i..].find("/>").unwrap()])
                .unwrap_or_else(|| panic!("{sensor} sensor"));
            assert!(s.contains("\"imu\""), "{sensor} on the imu site: {s}");
        }
        // So the parameter's default (identity) passes the model's reading through unchanged.
        let m = ImuMount::from_param(&[]).unwrap();
        assert!(m.is_identity());
        assert_eq!(m.to_base(base()), base());
        assert!(ImuMount::from_param(&[0.0, 0.0, 0.0])
            .unwrap()
            .is_identity());
    }

    /// REEM-C's URDF `imu_link`: rpy (π, 0, 0). Upright and turning left, a flipped IMU says
    /// "upside down, turning right"; the mount turns that back.
    #[test]
    fn flipped_mount_pi_0_0() {
        let m = ImuMount::from_param(&[PI, 0.0, 0.0]).unwrap();
        let upright = sample([0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.5]);
        let reported = m.from_base(upright);
        assert!(same_rotation(reported.orientation, [1.0, 0.0, 0.0, 0.0]));
        assert!(close(&reported.gyro, &[0.0, 0.0, -0.5], 1e-12));
        // Used as is, the reading means a fall (tilt π) and a right turn.
        assert!((tilt_rad(reported.projected_gravity()) - PI).abs() < 1e-9);
        let back = m.to_base(reported);
        assert!(close(&back.projected_gravity(), &[0.0, 0.0, -1.0], 1e-12));
        assert!(close(&back.gyro, &[0.0, 0.0, 0.5], 1e-12));
        // Exact, not only close: a quarter-turn mount only permutes and negates.
        let b = base();
        let back = m.to_base(m.from_base(b));
        assert_eq!(back.gyro, b.gyro);
        assert!(back.orientation == b.orientation || back.orientation == b.orientation.map(|v| -v));
        // Any base state survives the round trip, and gravity and yaw rate are the base's.
        let b = base();
        let back = m.to_base(m.from_base(b));
        assert!(same_rotation(back.orientation, b.orientation));
        assert!(close(
            &back.projected_gravity(),
            &b.projected_gravity(),
            1e-12
        ));
        assert!(close(&back.gyro, &b.gyro, 1e-12));
        // The same mount given as a quaternion (x, y, z, w) = (1, 0, 0, 0).
        let mq = ImuMount::from_param(&[1.0, 0.0, 0.0, 0.0]).unwrap();
        assert!(close(
            &mq.to_base(m.from_base(b)).projected_gravity(),
            &b.projected_gravity(),
            1e-12
        ));
    }

    /// rpy is URDF's fixed-axis convention: R = Rz(y) Ry(p) Rx(r), checked on basis vectors,
    /// and the gyro is rotated by R_m (not its transpose).
    #[test]
    fn rpy_convention_and_gyro_direction() {
        // yaw 90°: the IMU's x axis is the base's y axis, so ω_imu = (1, 0, 0) is ω_base = (0, 1, 0).
        let m = ImuMount::from_rpy(0.0, 0.0, FRAC_PI_2);
        let s = m.to_base(sample([0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0]));
        assert!(close(&s.gyro, &[0.0, 1.0, 0.0], 1e-12), "{:?}", s.gyro);
        // roll then yaw: Rz(90°)·Rx(90°) maps x→y, y→z, z→x.
        let m = ImuMount::from_rpy(FRAC_PI_2, 0.0, FRAC_PI_2);
        for (v, want) in [
            ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
            ([0.0, 1.0, 0.0], [0.0, 0.0, 1.0]),
            ([0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        ] {
            let s = m.to_base(sample([0.0, 0.0, 0.0, 1.0], v));
            assert!(close(&s.gyro, &want, 1e-12), "{v:?} -> {:?}", s.gyro);
        }
        // A small calibration error (the robustness box: up to 3° roll/pitch) on a level base:
        // the raw reading tilts by that much, the corrected one does not.
        let e = 3f64.to_radians();
        let m = ImuMount::from_rpy(e, -e, 0.0);
        let level = sample([0.0, 0.0, 0.0, 1.0], [0.0; 3]);
        let raw = m.from_base(level);
        assert!(tilt_rad(raw.projected_gravity()) > e);
        assert!(tilt_rad(m.to_base(raw).projected_gravity()) < 1e-12);
    }

    #[test]
    fn bad_parameters_are_named() {
        assert_eq!(
            ImuMount::from_param(&[1.0, 2.0]),
            Err(MountError::Length(2))
        );
        assert!(matches!(
            ImuMount::from_param(&[f64::NAN, 0.0, 0.0]),
            Err(MountError::NonFinite(_))
        ));
        let e = ImuMount::from_param(&[0.0, 0.0, 0.0, 2.0]).unwrap_err();
        assert!(e.to_string().contains("unit"), "{e}");
        let q = ImuMount::from_param(&[PI, 0.0, 0.0])
            .unwrap()
            .quaternion_xyzw();
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0], "exact: cos(pi/2) snapped to 0");
    }
}
