//! Forward kinematics of a chain of the MJCF's body tree (`mjcf::body_tree`): the orientation
//! of a site (a sole) in a body's frame (`base_link`) from the measured joint angles.
//!
//! Only orientations: the IMU check compares directions of gravity. Each body on the way is
//! its frame in its parent (`quat`) followed by its hinge joints turning about their axes, as
//! MuJoCo composes them; the site's own frame comes last.

use crate::core::mjcf::BodyTree;
use nalgebra::{Unit, UnitQuaternion, Vector3};

/// Why a chain cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum KinematicsError {
    #[error("MJCF has no body {0:?}")]
    NoBody(String),
    #[error("MJCF has no site {0:?}")]
    NoSite(String),
    #[error("site {site:?} is not below body {body:?} in the MJCF")]
    NotBelow { site: String, body: String },
    #[error(
        "joint {joint:?} (type {kind}) between {body:?} and {site:?} is not one of the measured \
         joints"
    )]
    Unmeasured {
        joint: String,
        kind: String,
        body: String,
        site: String,
    },
}

#[derive(Debug, Clone, PartialEq)]
enum Step {
    Fixed(UnitQuaternion<f64>),
    /// Turn about `axis` by the angle of measured joint `index`.
    Hinge {
        index: usize,
        axis: Unit<Vector3<f64>>,
    },
}

/// The rotations from a body's frame to a site's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Chain {
    steps: Vec<Step>,
    /// Measured joints (indices into the angle slice) the chain uses, for callers' checks.
    joints: Vec<usize>,
}

impl Chain {
    /// The chain from body `from` down to site `site`; every hinge on it must be one of
    /// `joints` (angles are then given in that order).
    pub fn new(
        tree: &BodyTree,
        from: &str,
        site: &str,
        joints: &[String],
    ) -> Result<Chain, KinematicsError> {
        let base = tree
            .body(from)
            .ok_or_else(|| KinematicsError::NoBody(from.into()))?;
        let (mut b, s) = tree
            .site(site)
            .ok_or_else(|| KinematicsError::NoSite(site.into()))?;
        // walk up from the site's body to `from`, then reverse
        let mut path = Vec::new();
        while b != base {
            path.push(b);
            b = tree.bodies[b]
                .parent
                .ok_or_else(|| KinematicsError::NotBelow {
                    site: site.into(),
                    body: from.into(),
                })?;
        }
        path.reverse();
        let mut steps = Vec::new();
        let mut used = Vec::new();
        for i in path {
            let body = &tree.bodies[i];
            steps.push(Step::Fixed(body.quat));
            for j in &body.joints {
                let index = joints.iter().position(|n| *n == j.name);
                match (j.kind.as_str(), index) {
                    ("hinge", Some(index)) => {
                        steps.push(Step::Hinge {
                            index,
                            axis: Unit::new_normalize(j.axis),
                        });
                        used.push(index);
                    }
                    _ => {
                        return Err(KinematicsError::Unmeasured {
                            joint: j.name.clone(),
                            kind: j.kind.clone(),
                            body: from.into(),
                            site: site.into(),
                        })
                    }
                }
            }
        }
        steps.push(Step::Fixed(s.quat));
        Ok(Chain {
            steps,
            joints: used,
        })
    }

    /// The measured joints the chain turns about (indices into the angles).
    pub fn joints(&self) -> &[usize] {
        &self.joints
    }

    /// The site's frame in the body's frame at joint angles `q` (in the order given to
    /// [`Chain::new`]).
    pub fn orientation(&self, q: &[f64]) -> UnitQuaternion<f64> {
        self.steps
            .iter()
            .fold(UnitQuaternion::identity(), |r, s| match s {
                Step::Fixed(f) => r * f,
                Step::Hinge { index, axis } => r * UnitQuaternion::from_axis_angle(axis, q[*index]),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::mjcf::body_tree;
    use crate::test_support::leg_joint_names;

    const MODEL: &str = include_str!("../../../sim_bridge/sim_bridge/model/reemc.xml");

    fn chains() -> (Chain, Chain) {
        let tree = body_tree(MODEL, "reemc.xml").unwrap();
        let names = leg_joint_names();
        (
            Chain::new(&tree, "base_link", "left_sole", &names).unwrap(),
            Chain::new(&tree, "base_link", "right_sole", &names).unwrap(),
        )
    }

    fn mat(q: &UnitQuaternion<f64>) -> [[f64; 3]; 3] {
        let m = q.to_rotation_matrix();
        let m = m.matrix();
        [0, 1, 2].map(|r| [0, 1, 2].map(|c| m[(r, c)]))
    }

    fn assert_mat(got: [[f64; 3]; 3], want: [[f64; 3]; 3]) {
        for r in 0..3 {
            for c in 0..3 {
                assert!(
                    (got[r][c] - want[r][c]).abs() < 1e-7,
                    "got {got:?}\nwant {want:?}"
                );
            }
        }
    }

    /// Golden values: MuJoCo's own `site_xmat` of `left_sole` / `right_sole` with the base at
    /// the identity (python: `mj_kinematics` on the project's MJCF, the joint angles below).
    #[test]
    fn matches_mujoco_forward_kinematics() {
        let (l, r) = chains();
        assert_eq!(l.joints(), [0, 1, 2, 3, 4, 5]);
        assert_eq!(r.joints(), [6, 7, 8, 9, 10, 11]);
        // all zero: both soles level with the base
        let z = [0.0; 12];
        assert_mat(
            mat(&l.orientation(&z)),
            [[1., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
        );
        assert_mat(
            mat(&r.orientation(&z)),
            [[1., 0., 0.], [0., 1., 0.], [0., 0., 1.]],
        );
        // every joint moved (values and matrices from MuJoCo 3)
        let q = [
            0.1, -0.05, -0.5, 0.9, -0.4, 0.03, -0.08, 0.06, -0.3, 0.7, -0.2, -0.04,
        ];
        assert_mat(mat(&l.orientation(&q)), GOLDEN_LEFT);
        assert_mat(mat(&r.orientation(&q)), GOLDEN_RIGHT);
    }

    const GOLDEN_LEFT: [[f64; 3]; 3] = [
        [0.995004165278, -0.099813450693, -0.001996532036],
        [0.099833416647, 0.994805171072, 0.019898756980],
        [-0.000000003205, -0.019998666693, 0.999800006667],
    ];
    const GOLDEN_RIGHT: [[f64; 3]; 3] = [
        [0.977884060915, 0.071975646819, 0.196372782414],
        [-0.066446812913, 0.997189601342, -0.034608091957],
        [-0.198311836413, 0.020794355969, 0.979918369201],
    ];

    #[test]
    fn errors_are_named() {
        let tree = body_tree(MODEL, "reemc.xml").unwrap();
        let names = leg_joint_names();
        let e = Chain::new(&tree, "base_link", "nope", &names).unwrap_err();
        assert_eq!(e, KinematicsError::NoSite("nope".into()));
        let e = Chain::new(&tree, "nobody", "left_sole", &names).unwrap_err();
        assert!(e.to_string().contains("no body"), "{e}");
        let e = Chain::new(&tree, "leg_right_1_link", "left_sole", &names).unwrap_err();
        assert!(matches!(e, KinematicsError::NotBelow { .. }), "{e}");
        let e = Chain::new(&tree, "base_link", "left_sole", &names[1..]).unwrap_err();
        assert!(e.to_string().contains("leg_left_1_joint"), "{e}");
    }
}
