//! Leg targets as `trajectory_msgs/JointTrajectory`, one message per position
//! `JointTrajectoryController` (PAL's REEM-C: `left_leg_controller`, `right_leg_controller`,
//! six joints each, topic `/<controller>/command`).
//!
//! Each message holds the controller's joints in the order the parameter lists them and one
//! point: the targets, reached at `time_from_start` = one control period, so the controller
//! interpolates over the tick and the next message replaces the rest. Never a non-finite value:
//! a target that is not finite refuses the whole tick (the caller publishes nothing).

use msgs::builtin_interfaces::{Duration, Time};
use msgs::std_msgs::Header;
use msgs::trajectory_msgs::{JointTrajectory, JointTrajectoryPoint};

/// Why a controller map or a tick's trajectories cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("trajectory_controllers: controller name {0:?} is not a ROS name token")]
    BadController(String),
    #[error("trajectory_controllers: {0:?} is listed twice")]
    DuplicateController(String),
    #[error("{0}.joints: empty (each controller needs its joints)")]
    NoJoints(String),
    #[error("{controller}.joints: {joint:?} is not a policy joint (policy: {policy:?})")]
    UnknownJoint {
        controller: String,
        joint: String,
        policy: Vec<String>,
    },
    #[error("{controller}.joints: {joint:?} is already commanded by {other}")]
    JointTwice {
        controller: String,
        joint: String,
        other: String,
    },
    #[error("trajectory_controllers: policy joints {0:?} are in no controller")]
    Uncovered(Vec<String>),
    #[error("control period {0} s is not a positive finite duration")]
    BadPeriod(f64),
    #[error("target {value} of {joint} is not finite: no trajectory sent")]
    NonFinite { joint: String, value: f64 },
    #[error("{got} targets for {want} policy joints")]
    Length { got: usize, want: usize },
}

/// One controller: its name, its joints, and where each is in policy order.
#[derive(Debug, Clone, PartialEq)]
struct Controller {
    name: String,
    joints: Vec<String>,
    index: Vec<usize>,
}

/// Controllers → joints, checked against the policy's joints.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerMap {
    controllers: Vec<Controller>,
    policy_len: usize,
    time_from_start: Duration,
}

impl ControllerMap {
    /// `entries` as the parameters give them (`trajectory_controllers` and each
    /// `<controller>.joints`); every policy joint must be in exactly one controller, so no
    /// joint is left holding a stale command.
    pub fn new(
        entries: &[(String, Vec<String>)],
        policy_joints: &[String],
        control_period_s: f64,
    ) -> Result<ControllerMap, TrajectoryError> {
        if !(control_period_s.is_finite() && control_period_s > 0.0) {
            return Err(TrajectoryError::BadPeriod(control_period_s));
        }
        let mut owner: Vec<Option<&str>> = vec![None; policy_joints.len()];
        let mut controllers = Vec::with_capacity(entries.len());
        for (name, joints) in entries {
            let token = name.chars().next().is_some_and(|c| c.is_ascii_alphabetic())
                && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
            if !token {
                return Err(TrajectoryError::BadController(name.clone()));
            }
            if controllers.iter().any(|c: &Controller| c.name == *name) {
                return Err(TrajectoryError::DuplicateController(name.clone()));
            }
            if joints.is_empty() {
                return Err(TrajectoryError::NoJoints(name.clone()));
            }
            let mut index = Vec::with_capacity(joints.len());
            for j in joints {
                let i = policy_joints.iter().position(|p| p == j).ok_or_else(|| {
                    TrajectoryError::UnknownJoint {
                        controller: name.clone(),
                        joint: j.clone(),
                        policy: policy_joints.to_vec(),
                    }
                })?;
                if let Some(other) = owner[i] {
                    return Err(TrajectoryError::JointTwice {
                        controller: name.clone(),
                        joint: j.clone(),
                        other: other.to_owned(),
                    });
                }
                owner[i] = Some(name);
                index.push(i);
            }
            controllers.push(Controller {
                name: name.clone(),
                joints: joints.clone(),
                index,
            });
        }
        let uncovered: Vec<String> = policy_joints
            .iter()
            .zip(&owner)
            .filter(|(_, o)| o.is_none())
            .map(|(j, _)| j.clone())
            .collect();
        if !controllers.is_empty() && !uncovered.is_empty() {
            return Err(TrajectoryError::Uncovered(uncovered));
        }
        let nanos = (control_period_s * 1e9).round() as i64;
        let t = Time::from_nanos(nanos);
        Ok(ControllerMap {
            controllers,
            policy_len: policy_joints.len(),
            time_from_start: Duration {
                sec: t.sec,
                nanosec: t.nanosec,
            },
        })
    }

    pub fn is_empty(&self) -> bool {
        self.controllers.is_empty()
    }

    /// Controller names, in parameter order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.controllers.iter().map(|c| c.name.as_str())
    }

    /// The command topic of each controller, `/<controller>/command` (ros_control's).
    pub fn topics(&self) -> Vec<String> {
        self.names().map(|n| format!("/{n}/command")).collect()
    }

    /// One message per controller for the targets (policy order), stamped `stamp` (zero =
    /// "start now" to a JointTrajectoryController). All or nothing.
    pub fn build(
        &self,
        targets: &[f64],
        stamp: Time,
    ) -> Result<Vec<JointTrajectory>, TrajectoryError> {
        if targets.len() != self.policy_len {
            return Err(TrajectoryError::Length {
                got: targets.len(),
                want: self.policy_len,
            });
        }
        self.controllers
            .iter()
            .map(|c| {
                let mut positions = Vec::with_capacity(c.index.len());
                for (j, &i) in c.joints.iter().zip(&c.index) {
                    let v = targets[i];
                    if !v.is_finite() {
                        return Err(TrajectoryError::NonFinite {
                            joint: j.clone(),
                            value: v,
                        });
                    }
                    positions.push(v);
                }
                Ok(JointTrajectory {
                    header: Header {
                        stamp,
                        frame_id: String::new(),
                    },
                    joint_names: c.joints.clone(),
                    points: vec![JointTrajectoryPoint {
                        positions,
                        time_from_start: self.time_from_start,
                        ..Default::default()
                    }],
                })
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::leg_joint_names;

    fn pal() -> Vec<(String, Vec<String>)> {
        ["left", "right"]
            .iter()
            .map(|s| {
                (
                    format!("{s}_leg_controller"),
                    (1..=6).map(|i| format!("leg_{s}_{i}_joint")).collect(),
                )
            })
            .collect()
    }

    #[test]
    fn pal_controllers_one_point_one_period() {
        let names = leg_joint_names();
        let m = ControllerMap::new(&pal(), &names, 0.02).unwrap();
        assert_eq!(
            m.topics(),
            [
                "/left_leg_controller/command",
                "/right_leg_controller/command"
            ]
        );
        let targets: Vec<f64> = (0..12).map(|i| 0.1 * i as f64).collect();
        let stamp = Time { sec: 3, nanosec: 7 };
        let msgs = m.build(&targets, stamp).unwrap();
        assert_eq!(msgs.len(), 2);
        for (k, t) in msgs.iter().enumerate() {
            assert_eq!(t.header.stamp, stamp);
            assert_eq!(t.joint_names.len(), 6);
            assert_eq!(t.points.len(), 1);
            let p = &t.points[0];
            assert_eq!(
                p.time_from_start,
                Duration {
                    sec: 0,
                    nanosec: 20_000_000
                }
            );
            assert!(p.velocities.is_empty() && p.accelerations.is_empty() && p.effort.is_empty());
            for (j, name) in t.joint_names.iter().enumerate() {
                let i = names.iter().position(|n| n == name).unwrap();
                assert_eq!(p.positions[j], targets[i], "{name} matched by name");
                assert_eq!(i, 6 * k + j);
            }
        }
        // Serialises (the golden-byte layout is tested in msgs).
        msgs::cdr::to_payload(&msgs[0]).unwrap();
    }

    /// A controller lists its joints in its own order; targets follow the names.
    #[test]
    fn controller_order_is_its_own() {
        let names = leg_joint_names();
        let mut e = pal();
        e[0].1.reverse();
        e.swap(0, 1);
        let m = ControllerMap::new(&e, &names, 0.005).unwrap();
        let targets: Vec<f64> = (0..12).map(f64::from).collect();
        let msgs = m.build(&targets, Time::ZERO).unwrap();
        assert_eq!(msgs[1].joint_names[0], "leg_left_6_joint");
        assert_eq!(msgs[1].points[0].positions[0], 5.0);
        assert_eq!(
            msgs[0].points[0].positions,
            [6.0, 7.0, 8.0, 9.0, 10.0, 11.0]
        );
        assert_eq!(
            msgs[0].points[0].time_from_start,
            Duration {
                sec: 0,
                nanosec: 5_000_000
            }
        );
        // Nothing configured: nothing to send.
        let none = ControllerMap::new(&[], &names, 0.02).unwrap();
        assert!(none.is_empty() && none.build(&targets, Time::ZERO).unwrap().is_empty());
    }

    #[test]
    fn never_a_non_finite_value() {
        let names = leg_joint_names();
        let m = ControllerMap::new(&pal(), &names, 0.02).unwrap();
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut t = vec![0.0; 12];
            t[9] = bad;
            let e = m.build(&t, Time::ZERO).unwrap_err();
            assert!(
                matches!(&e, TrajectoryError::NonFinite { joint, .. } if joint == "leg_right_4_joint"),
                "{e}"
            );
        }
        assert!(matches!(
            m.build(&[0.0; 11], Time::ZERO),
            Err(TrajectoryError::Length { got: 11, want: 12 })
        ));
    }

    #[test]
    fn bad_maps_are_named() {
        let names = leg_joint_names();
        let bad = |e: Vec<(String, Vec<String>)>| ControllerMap::new(&e, &names, 0.02).unwrap_err();
        let mut e = pal();
        e[1].1[0] = "leg_left_9_joint".into();
        assert!(bad(e).to_string().contains("leg_left_9_joint"));
        let mut e = pal();
        e[1].1[0] = "leg_left_1_joint".into();
        assert!(matches!(bad(e), TrajectoryError::JointTwice { .. }));
        let mut e = pal();
        e[1].1.pop();
        assert_eq!(
            bad(e),
            TrajectoryError::Uncovered(vec!["leg_right_6_joint".into()])
        );
        let mut e = pal();
        e[1].0 = e[0].0.clone();
        assert!(matches!(bad(e), TrajectoryError::DuplicateController(_)));
        let mut e = pal();
        e[0].0 = "left/leg".into();
        assert!(matches!(bad(e), TrajectoryError::BadController(_)));
        let mut e = pal();
        e[0].1.clear();
        assert!(matches!(bad(e), TrajectoryError::NoJoints(_)));
        assert!(ControllerMap::new(&pal(), &names, 0.0).is_err());
        assert!(ControllerMap::new(&pal(), &names, f64::NAN).is_err());
    }
}
