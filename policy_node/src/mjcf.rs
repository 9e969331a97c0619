//! The few facts the node reads from the robot's MJCF itself: the joints its actuators drive.
//!
//! The contract's MJCF hash says which file a policy was trained on; the joint set says whether
//! the policy commands this robot's joints (a contract edited by hand can rename one and keep
//! the hash). Only the `<actuator>` section's `joint="…"` attributes are read: the project's
//! model writes one actuator element per joint, as MuJoCo requires.

use std::path::Path;

/// Why the MJCF's actuated joints cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum MjcfError {
    #[error("cannot read MJCF {path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("MJCF {0}: no <actuator> section")]
    NoActuators(String),
    #[error("MJCF {0}: an actuator's joint attribute is not closed")]
    Malformed(String),
}

/// The joints the `<actuator>` section drives, in actuator order (= policy order in this
/// project's model).
pub fn actuated_joints(xml: &str, name: &str) -> Result<Vec<String>, MjcfError> {
    let start = xml
        .find("<actuator>")
        .ok_or_else(|| MjcfError::NoActuators(name.into()))?;
    let end = xml[start..]
        .find("</actuator>")
        .map(|e| start + e)
        .ok_or_else(|| MjcfError::NoActuators(name.into()))?;
    let section = strip_comments(&xml[start..end]);
    let mut out = Vec::new();
    let mut rest = section.as_str();
    while let Some(i) = rest.find(" joint=\"") {
        rest = &rest[i + 8..];
        let close = rest
            .find('"')
            .ok_or_else(|| MjcfError::Malformed(name.into()))?;
        out.push(rest[..close].to_owned());
        rest = &rest[close..];
    }
    Ok(out)
}

/// [`actuated_joints`] of a file.
pub fn actuated_joints_of(path: &Path) -> Result<Vec<String>, MjcfError> {
    let name = path.display().to_string();
    let xml = std::fs::read_to_string(path).map_err(|error| MjcfError::Io {
        path: name.clone(),
        error,
    })?;
    actuated_joints(&xml, &name)
}

fn strip_comments(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find("<!--") {
        out.push_str(&rest[..i]);
        rest = rest[i..].find("-->").map_or("", |e| &rest[i + e + 3..]);
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_support::leg_joint_names;

    #[test]
    fn project_model_actuates_the_twelve_leg_joints_in_policy_order() {
        let xml = include_str!("../../sim_bridge/sim_bridge/model/reemc.xml");
        assert_eq!(
            actuated_joints(xml, "reemc.xml").unwrap(),
            leg_joint_names()
        );
    }

    #[test]
    fn comments_and_errors() {
        let xml = "<mujoco><actuator>\n<!-- <position joint=\"old\"/> -->\n\
                   <position name=\"a\" joint=\"j1\" kp=\"1\"/><motor joint=\"j2\"/></actuator></mujoco>";
        assert_eq!(actuated_joints(xml, "m").unwrap(), ["j1", "j2"]);
        assert!(matches!(
            actuated_joints("<mujoco/>", "m"),
            Err(MjcfError::NoActuators(_))
        ));
        assert!(actuated_joints("<actuator><position joint=\"x", "m").is_err());
        let e = actuated_joints_of(Path::new("/nonexistent.xml")).unwrap_err();
        let s = e.to_string();
        assert_eq!(s.matches("os error").count(), 1, "{s}");
    }
}
