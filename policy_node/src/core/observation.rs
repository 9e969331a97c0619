//! Sensor messages → validated samples in policy order → the observation vector.
//!
//! Exactly the training definition (`observation.segments` of the contract, in the contract's
//! order, `value = scale · (raw − offset)`):
//! * joint data matched **by name** (order and extra joints in the message do not matter);
//! * projected gravity `R(q)ᵀ · (0, 0, −1)` with `q` the IMU orientation in ROS order
//!   `(x, y, z, w)` (base orientation in the world frame);
//! * yaw rate = gyro z in the base frame;
//! * both from the IMU reading ([`crate::core::imu`]) turned into `base_link` first
//!   ([`imu_sample_in_base`], the mount in [`crate::core::imu_mount`]);
//! * the clamped command, the previous action, the gait clock inputs.

use crate::core::contract::{Contract, SegmentKind};
use crate::core::imu::ImuSample;
use crate::core::imu_mount::ImuMount;
use msgs::builtin_interfaces::Time;
use msgs::sensor_msgs::{Imu, JointState};
use std::collections::HashMap;

/// Why a sensor message cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("JointState lacks policy joints {0:?}")]
    MissingJoints(Vec<String>),
    #[error("JointState names policy joint {0:?} more than once")]
    DuplicateJoint(String),
    #[error("JointState.{field} has {len} entries for {names} names")]
    LengthMismatch {
        field: &'static str,
        len: usize,
        names: usize,
    },
    #[error("JointState.{field} of {joint} is not finite ({value})")]
    NonFiniteJoint {
        field: &'static str,
        joint: String,
        value: f64,
    },
    #[error("Imu.{0} is not finite")]
    NonFiniteImu(&'static str),
    #[error("Imu.orientation is not a unit quaternion (norm {0})")]
    BadQuaternion(f64),
    #[error("Imu reports no orientation (orientation_covariance[0] = -1)")]
    NoOrientation,
}

/// Joint positions and velocities in policy order.
#[derive(Debug, Clone, PartialEq)]
pub struct JointSample {
    pub stamp: Time,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
}

/// Maps `JointState` messages to policy order, by name. Caches the index map for the last
/// name list seen, so a steady stream costs one list comparison per message.
#[derive(Debug, Clone)]
pub struct JointMapper {
    policy: Vec<String>,
    cached_names: Vec<String>,
    cached_index: Vec<usize>,
}

impl JointMapper {
    pub fn new(contract: &Contract) -> JointMapper {
        JointMapper {
            policy: contract.joint_names().map(str::to_owned).collect(),
            cached_names: Vec::new(),
            cached_index: Vec::new(),
        }
    }

    fn index(&mut self, names: &[String]) -> Result<&[usize], SensorError> {
        if names != self.cached_names.as_slice() || self.cached_index.is_empty() {
            let mut at: HashMap<&str, usize> = HashMap::with_capacity(names.len());
            let mut dup = None;
            for (i, n) in names.iter().enumerate() {
                if at.insert(n.as_str(), i).is_some() && self.policy.iter().any(|p| p == n) {
                    dup = Some(n.clone());
                }
            }
            if let Some(d) = dup {
                return Err(SensorError::DuplicateJoint(d));
            }
            let missing: Vec<String> = self
                .policy
                .iter()
                .filter(|p| !at.contains_key(p.as_str()))
                .cloned()
                .collect();
            if !missing.is_empty() {
                return Err(SensorError::MissingJoints(missing));
            }
            self.cached_index = self.policy.iter().map(|p| at[p.as_str()]).collect();
            self.cached_names = names.to_vec();
        }
        Ok(&self.cached_index)
    }

    /// Validate a message and extract positions and velocities in policy order. Extra joints
    /// are ignored; values of extra joints are not checked.
    pub fn convert(&mut self, js: &JointState) -> Result<JointSample, SensorError> {
        let names = js.name.len();
        for (field, len) in [
            ("position", js.position.len()),
            ("velocity", js.velocity.len()),
        ] {
            if len != names {
                return Err(SensorError::LengthMismatch { field, len, names });
            }
        }
        let policy = self.policy.clone();
        let idx = self.index(&js.name)?;
        let mut position = Vec::with_capacity(idx.len());
        let mut velocity = Vec::with_capacity(idx.len());
        for (p, &i) in idx.iter().enumerate() {
            for (field, v, out) in [
                ("position", js.position[i], &mut position),
                ("velocity", js.velocity[i], &mut velocity),
            ] {
                if !v.is_finite() {
                    return Err(SensorError::NonFiniteJoint {
                        field,
                        joint: policy[p].clone(),
                        value: v,
                    });
                }
                out.push(v);
            }
        }
        Ok(JointSample {
            stamp: js.header.stamp,
            position,
            velocity,
        })
    }
}

/// Validate an IMU message.
pub fn imu_sample(imu: &Imu) -> Result<ImuSample, SensorError> {
    let o = &imu.orientation;
    let q = [o.x, o.y, o.z, o.w];
    if q.iter().any(|v| !v.is_finite()) {
        return Err(SensorError::NonFiniteImu("orientation"));
    }
    if imu.orientation_covariance[0] == -1.0 {
        return Err(SensorError::NoOrientation);
    }
    let g = &imu.angular_velocity;
    let gyro = [g.x, g.y, g.z];
    if gyro.iter().any(|v| !v.is_finite()) {
        return Err(SensorError::NonFiniteImu("angular_velocity"));
    }
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > 0.1 {
        return Err(SensorError::BadQuaternion(norm));
    }
    let orientation = q.map(|v| v / norm);
    Ok(ImuSample {
        stamp: imu.header.stamp,
        orientation,
        gyro,
    })
}

/// Validate an IMU message and turn it into the base frame ([`ImuMount`]): what projected
/// gravity and yaw rate are computed from.
pub fn imu_sample_in_base(imu: &Imu, mount: &ImuMount) -> Result<ImuSample, SensorError> {
    imu_sample(imu).map(|s| mount.to_base(s))
}

/// Builds the observation vector from the contract's segment table.
#[derive(Debug, Clone)]
pub struct ObservationBuilder {
    size: usize,
    defaults: Vec<f64>,
    segments: Vec<(SegmentKind, usize, Vec<f64>, bool)>,
}

/// Everything one observation is made of.
#[derive(Debug, Clone, Copy)]
pub struct ObservationInputs<'a> {
    pub joints: &'a JointSample,
    pub imu: &'a ImuSample,
    /// The clamped command `(vx, vy, yaw_rate)`, before observation scaling.
    pub command: [f64; 3],
    pub last_action: &'a [f32],
    pub clock: [f32; 2],
}

impl ObservationBuilder {
    pub fn new(contract: &Contract) -> ObservationBuilder {
        ObservationBuilder {
            size: contract.observation_size,
            defaults: contract.joints.iter().map(|j| j.default).collect(),
            segments: contract
                .segments
                .iter()
                .map(|s| (s.kind, s.start, s.scale.clone(), s.offset_default))
                .collect(),
        }
    }

    pub fn size(&self) -> usize {
        self.size
    }

    /// Fill `out` (length = observation size).
    pub fn build(&self, inp: &ObservationInputs<'_>, out: &mut [f32]) {
        assert_eq!(out.len(), self.size, "observation buffer size");
        for (kind, start, scale, offset_default) in &self.segments {
            let mut put = |i: usize, raw: f64| out[start + i] = (scale[i] * raw) as f32;
            match kind {
                SegmentKind::YawRate => put(0, inp.imu.gyro[2]),
                SegmentKind::ProjectedGravity => {
                    for (i, g) in inp.imu.projected_gravity().into_iter().enumerate() {
                        put(i, g);
                    }
                }
                SegmentKind::Command => {
                    for (i, c) in inp.command.into_iter().enumerate() {
                        put(i, c);
                    }
                }
                SegmentKind::JointPos => {
                    for (i, p) in inp.joints.position.iter().enumerate() {
                        put(
                            i,
                            if *offset_default {
                                p - self.defaults[i]
                            } else {
                                *p
                            },
                        );
                    }
                }
                SegmentKind::JointVel => {
                    for (i, v) in inp.joints.velocity.iter().enumerate() {
                        put(i, *v);
                    }
                }
                SegmentKind::LastAction => {
                    for (i, a) in inp.last_action.iter().enumerate() {
                        put(i, f64::from(*a));
                    }
                }
                SegmentKind::Clock => {
                    put(0, f64::from(inp.clock[0]));
                    put(1, f64::from(inp.clock[1]));
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::{leg_joint_names, synthetic_contract};
    use msgs::geometry_msgs::Quaternion as RosQ;

    fn js(names: &[&str], pos: &[f64], vel: &[f64]) -> JointState {
        JointState {
            name: names.iter().map(|s| s.to_string()).collect(),
            position: pos.to_vec(),
            velocity: vel.to_vec(),
            ..Default::default()
        }
    }

    fn imu(x: f64, y: f64, z: f64, w: f64) -> Imu {
        Imu {
            orientation: RosQ { x, y, z, w },
            ..Default::default()
        }
    }

    #[test]
    fn imu_validation() {
        assert!(imu_sample(&imu(0.0, 0.0, 0.0, 1.0)).is_ok());
        let s = imu_sample(&imu(0.0, 0.0, 0.0, 1.05)).unwrap(); // slightly off: normalised
        assert!((s.orientation[3] - 1.0).abs() < 1e-12);
        assert_eq!(
            imu_sample(&imu(0.0, 0.0, 0.0, 0.0)),
            Err(SensorError::BadQuaternion(0.0))
        );
        assert_eq!(
            imu_sample(&imu(f64::NAN, 0.0, 0.0, 1.0)),
            Err(SensorError::NonFiniteImu("orientation"))
        );
        let mut m = imu(0.0, 0.0, 0.0, 1.0);
        m.angular_velocity.z = f64::INFINITY;
        assert_eq!(
            imu_sample(&m),
            Err(SensorError::NonFiniteImu("angular_velocity"))
        );
        let mut m = imu(0.0, 0.0, 0.0, 1.0);
        m.orientation_covariance[0] = -1.0;
        assert_eq!(imu_sample(&m), Err(SensorError::NoOrientation));
        // accelerometer NaN is not used by the policy and is not an error
        let mut m = imu(0.0, 0.0, 0.0, 1.0);
        m.linear_acceleration.x = f64::NAN;
        assert!(imu_sample(&m).is_ok());
    }

    /// A flipped IMU (REEM-C's `imu_link`, rpy (π, 0, 0)) on an upright base reports
    /// (x, y, z, w) = (1, 0, 0, 0) and a negated yaw rate; in the base frame it is upright.
    #[test]
    fn imu_in_base_frame() {
        let mut m = imu(1.0, 0.0, 0.0, 0.0);
        m.angular_velocity.z = -0.5;
        let flipped = ImuMount::from_param(&[std::f64::consts::PI, 0.0, 0.0]).unwrap();
        let s = imu_sample_in_base(&m, &flipped).unwrap();
        let g = s.projected_gravity();
        assert!(g[0].abs() < 1e-12 && g[1].abs() < 1e-12 && (g[2] + 1.0).abs() < 1e-12);
        assert!((s.gyro[2] - 0.5).abs() < 1e-12);
        // Invalid input is refused before the transform, as before.
        m.orientation.w = f64::NAN;
        assert_eq!(
            imu_sample_in_base(&m, &flipped),
            Err(SensorError::NonFiniteImu("orientation"))
        );
        // The identity mount changes nothing.
        let m = imu(0.1, -0.2, 0.3, (1.0f64 - 0.14).sqrt());
        assert_eq!(imu_sample_in_base(&m, &ImuMount::IDENTITY), imu_sample(&m));
    }

    #[test]
    fn joints_by_name_reordered_with_extras() {
        let c = synthetic_contract();
        let mut m = JointMapper::new(&c);
        let names = leg_joint_names();
        // reversed order plus extra joints interleaved
        let mut msg_names: Vec<&str> = vec!["torso_1_joint"];
        let mut pos = vec![99.0];
        let mut vel = vec![f64::NAN]; // extra joint's NaN is ignored
        for (i, n) in names.iter().enumerate().rev() {
            msg_names.push(n);
            pos.push(i as f64 * 0.01);
            vel.push(-(i as f64));
            if i == 5 {
                msg_names.push("head_1_joint");
                pos.push(-5.0);
                vel.push(0.0);
            }
        }
        let s = m.convert(&js(&msg_names, &pos, &vel)).unwrap();
        for i in 0..12 {
            assert_eq!(s.position[i], i as f64 * 0.01);
            assert_eq!(s.velocity[i], -(i as f64));
        }
        // cached map reused for the same names, rebuilt for others
        let s2 = m.convert(&js(&msg_names, &pos, &vel)).unwrap();
        assert_eq!(s, s2);
        let fwd: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
        let p: Vec<f64> = (0..12).map(|i| i as f64).collect();
        let s3 = m.convert(&js(&fwd, &p, &p)).unwrap();
        assert_eq!(s3.position, p);
    }

    #[test]
    fn joint_errors() {
        let c = synthetic_contract();
        let mut m = JointMapper::new(&c);
        let names = leg_joint_names();
        let all: Vec<&str> = names.iter().map(|s| s.as_str()).collect();
        let z = vec![0.0; 12];
        // missing
        let e = m.convert(&js(&all[1..], &z[1..], &z[1..])).unwrap_err();
        assert_eq!(
            e,
            SensorError::MissingJoints(vec!["leg_left_1_joint".into()])
        );
        // duplicated policy joint
        let mut dup = all.clone();
        dup.push("leg_right_3_joint");
        let z13 = vec![0.0; 13];
        assert_eq!(
            m.convert(&js(&dup, &z13, &z13)).unwrap_err(),
            SensorError::DuplicateJoint("leg_right_3_joint".into())
        );
        // duplicated extra joint is fine
        let mut dup = all.clone();
        dup.extend(["arm", "arm"]);
        let z14 = vec![0.0; 14];
        assert!(m.convert(&js(&dup, &z14, &z14)).is_ok());
        // wrong lengths
        assert_eq!(
            m.convert(&js(&all, &z[..11], &z)).unwrap_err(),
            SensorError::LengthMismatch {
                field: "position",
                len: 11,
                names: 12
            }
        );
        assert_eq!(
            m.convert(&js(&all, &z, &[])).unwrap_err(),
            SensorError::LengthMismatch {
                field: "velocity",
                len: 0,
                names: 12
            }
        );
        // non-finite
        let mut p = z.clone();
        p[4] = f64::NEG_INFINITY;
        assert!(matches!(
            m.convert(&js(&all, &p, &z)).unwrap_err(),
            SensorError::NonFiniteJoint { field: "position", joint, .. } if joint == "leg_left_5_joint"
        ));
        let mut v = z.clone();
        v[11] = f64::NAN;
        assert!(matches!(
            m.convert(&js(&all, &z, &v)).unwrap_err(),
            SensorError::NonFiniteJoint { field: "velocity", joint, .. } if joint == "leg_right_6_joint"
        ));
        // empty message
        assert!(
            matches!(m.convert(&JointState::default()).unwrap_err(), SensorError::MissingJoints(v) if v.len() == 12)
        );
    }

    #[test]
    fn observation_layout_and_scales() {
        let c = synthetic_contract();
        let b = ObservationBuilder::new(&c);
        assert_eq!(b.size(), 45);
        let joints = JointSample {
            stamp: Time::ZERO,
            position: c
                .joints
                .iter()
                .enumerate()
                .map(|(i, j)| j.default + 0.01 * i as f64)
                .collect(),
            velocity: (0..12).map(|i| i as f64 - 6.0).collect(),
        };
        let t: f64 = 0.2;
        let imu = ImuSample {
            stamp: Time::ZERO,
            orientation: [0.0, (t / 2.0).sin(), 0.0, (t / 2.0).cos()],
            gyro: [0.1, 0.2, 0.8],
        };
        let last: Vec<f32> = (0..12).map(|i| 0.05 * i as f32).collect();
        let mut out = vec![f32::NAN; 45];
        b.build(
            &ObservationInputs {
                joints: &joints,
                imu: &imu,
                command: [0.5, -0.2, 0.4],
                last_action: &last,
                clock: [0.25, -0.5],
            },
            &mut out,
        );
        assert!(out.iter().all(|v| v.is_finite()));
        assert!((out[0] - 0.8 * 0.25).abs() < 1e-7, "yaw rate ×0.25");
        assert!((out[1] - t.sin() as f32).abs() < 1e-7);
        assert!(out[2].abs() < 1e-7);
        assert!((out[3] + t.cos() as f32).abs() < 1e-7);
        assert_eq!(&out[4..7], &[1.0, -0.4, 0.1], "command × [2, 2, 0.25]");
        for i in 0..12 {
            assert!(
                (out[7 + i] - 0.01 * i as f32).abs() < 1e-6,
                "joint_pos - default"
            );
            assert_eq!(out[19 + i], i as f32 - 6.0);
            assert_eq!(out[31 + i], last[i]);
        }
        assert_eq!(&out[43..45], &[0.25, -0.5]);
    }
}
