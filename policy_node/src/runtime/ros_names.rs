//! ROS 2 names: the node's name and namespace after `__node` / `__ns` remaps, topic name
//! expansion (relative, absolute, `~/` private) and remapping, and the node-name patterns of
//! parameter files (`/**`, `*`). As rcl and rclcpp do it (`rcl/remap.c`, `rcl/expand_topic_name.c`,
//! `rclcpp/parameter_map.cpp`), so a launch file written for a C++ node works unchanged.

use crate::runtime::ros_args::{Remap, RemapKind, RemapScope};

/// Why a name cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    #[error("node name {0:?}: only letters, digits and '_', not starting with a digit")]
    NodeName(String),
    #[error("namespace {0:?}: must be '/' or '/token(/token)*' (letters, digits, '_')")]
    Namespace(String),
    #[error("topic name {name:?} (expanded {expanded:?}): {why}")]
    Topic {
        name: String,
        expanded: String,
        why: &'static str,
    },
}

/// The node's name and namespace as the graph sees them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodeIdentity {
    pub name: String,
    /// Fully qualified: `/` or `/a/b`.
    pub namespace: String,
}

impl NodeIdentity {
    /// `/ns/name`.
    pub fn fully_qualified(&self) -> String {
        if self.namespace == "/" {
            format!("/{}", self.name)
        } else {
            format!("{}/{}", self.namespace, self.name)
        }
    }

    /// The node's identity after the rules: the first `__node` rule for every node or for
    /// `name`, then the first `__ns` rule for every node or for the *new* name (rcl_node_init's
    /// order).
    pub fn resolve(name: &str, namespace: &str, remaps: &[Remap]) -> Result<Self, NameError> {
        let applies = |r: &Remap, node: &str| r.node.as_deref().is_none_or(|n| n == node);
        let name = remaps
            .iter()
            .find_map(|r| match &r.kind {
                RemapKind::NodeName(n) if applies(r, name) => Some(n.clone()),
                _ => None,
            })
            .unwrap_or_else(|| name.to_owned());
        let namespace = remaps
            .iter()
            .find_map(|r| match &r.kind {
                RemapKind::Namespace(ns) if applies(r, &name) => Some(ns.clone()),
                _ => None,
            })
            .unwrap_or_else(|| namespace.to_owned());
        // rcl_node_init: an empty namespace is `/`, a relative one is made absolute.
        let namespace = if namespace.starts_with('/') {
            namespace
        } else {
            format!("/{namespace}")
        };
        if !valid_token(&name) {
            return Err(NameError::NodeName(name));
        }
        if namespace != "/"
            && (namespace.ends_with('/') || !namespace[1..].split('/').all(valid_token))
        {
            return Err(NameError::Namespace(namespace));
        }
        Ok(NodeIdentity { name, namespace })
    }

    /// `name` expanded against this node: `/abs` stays, `rel` goes into the namespace, `~`
    /// and `~/x` into the node's own, `{node}` and `{ns}` / `{namespace}` are substituted.
    pub fn expand(&self, name: &str) -> Result<String, NameError> {
        let subst = name
            .replace("{node}", &self.name)
            .replace("{namespace}", &self.namespace)
            .replace("{ns}", &self.namespace);
        let expanded = if subst == "~" {
            self.fully_qualified()
        } else if let Some(rest) = subst.strip_prefix("~/") {
            format!("{}/{rest}", self.fully_qualified())
        } else if subst.starts_with('/') {
            subst
        } else if self.namespace == "/" {
            format!("/{subst}")
        } else {
            format!("{}/{subst}", self.namespace)
        };
        let bad = |why| {
            Err(NameError::Topic {
                name: name.to_owned(),
                expanded: expanded.clone(),
                why,
            })
        };
        if expanded.len() <= 1 || expanded.ends_with('/') {
            return bad("must not be empty or end with '/'");
        }
        if expanded.contains("//") {
            return bad("has an empty token ('//')");
        }
        if !expanded[1..].split('/').all(valid_token) {
            return bad("tokens are letters, digits and '_', not starting with a digit");
        }
        Ok(expanded)
    }

    /// A topic's name as the node uses it: expanded, then the first matching topic rule for
    /// every node or for this node (its match and replacement expanded the same way).
    pub fn resolve_topic(&self, name: &str, remaps: &[Remap]) -> Result<String, NameError> {
        let expanded = self.expand(name)?;
        for r in remaps {
            let RemapKind::Name { scope, from, to } = &r.kind else {
                continue;
            };
            if *scope == RemapScope::Services || r.node.as_deref().is_some_and(|n| n != self.name) {
                continue;
            }
            // rcl skips a rule whose match does not expand rather than failing on it.
            if self.expand(from).ok().as_deref() == Some(expanded.as_str()) {
                return self.expand(to);
            }
        }
        Ok(expanded)
    }
}

/// rcl/rmw name token: `[A-Za-z_][A-Za-z0-9_]*`.
fn valid_token(t: &str) -> bool {
    let mut c = t.chars();
    c.next()
        .is_some_and(|f| f.is_ascii_alphabetic() || f == '_')
        && c.all(|x| x.is_ascii_alphanumeric() || x == '_')
}

/// Whether a parameter file's node key (`policy_node`, `/reemc/policy_node`, `/**`,
/// `/**/policy_node`, `/reemc/*`) names the node `fqn`. As rclcpp: a key without a leading `/`
/// is taken from the root (so `policy_node:` does not match `/reemc/policy_node`), `*` is one
/// token and `/**` any number of them, zero included.
pub fn node_pattern_matches(pattern: &str, fqn: &str) -> bool {
    fn go(p: &[&str], n: &[&str]) -> bool {
        match p.split_first() {
            None => n.is_empty(),
            Some((&"**", rest)) => (0..=n.len()).any(|k| go(rest, &n[k..])),
            Some((&tok, rest)) => n
                .split_first()
                .is_some_and(|(first, nrest)| (tok == "*" || tok == *first) && go(rest, nrest)),
        }
    }
    let p: Vec<&str> = pattern.trim_start_matches('/').split('/').collect();
    let n: Vec<&str> = fqn.trim_start_matches('/').split('/').collect();
    go(&p, &n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::runtime::ros_args::remap_rule;

    fn rules(rs: &[&str]) -> Vec<Remap> {
        rs.iter().map(|r| remap_rule(r).unwrap()).collect()
    }

    /// The Jazzy guide's example: `talker --ros-args -r __ns:=/demo -r __node:=my_talker -r
    /// chatter:=my_topic` publishes `/demo/my_topic` as node `/demo/my_talker`.
    #[test]
    fn guide_example() {
        let r = rules(&["__ns:=/demo", "__node:=my_talker", "chatter:=my_topic"]);
        let id = NodeIdentity::resolve("talker", "/", &r).unwrap();
        assert_eq!(id.fully_qualified(), "/demo/my_talker");
        assert_eq!(id.resolve_topic("chatter", &r).unwrap(), "/demo/my_topic");
        // An absolute name is not moved by the namespace.
        assert_eq!(id.resolve_topic("/chatter", &r).unwrap(), "/chatter");
    }

    /// The issue's line: `-r /imu/data:=/base_imu -r __ns:=/reemc`.
    #[test]
    fn issue_example() {
        let r = rules(&["/imu/data:=/base_imu", "__ns:=/reemc"]);
        let id = NodeIdentity::resolve("policy_node", "/", &r).unwrap();
        assert_eq!(id.fully_qualified(), "/reemc/policy_node");
        assert_eq!(id.resolve_topic("/imu/data", &r).unwrap(), "/base_imu");
        assert_eq!(id.resolve_topic("imu/data", &r).unwrap(), "/reemc/imu/data");
        assert_eq!(
            id.resolve_topic("/joint_states", &r).unwrap(),
            "/joint_states"
        );
        // A relative match is expanded in the node's namespace before comparing.
        let r = rules(&["__ns:=/reemc", "imu/data:=base_imu"]);
        let id = NodeIdentity::resolve("policy_node", "/", &r).unwrap();
        assert_eq!(id.resolve_topic("imu/data", &r).unwrap(), "/reemc/base_imu");
        assert_eq!(
            id.resolve_topic("/reemc/imu/data", &r).unwrap(),
            "/reemc/base_imu"
        );
        assert_eq!(id.resolve_topic("/imu/data", &r).unwrap(), "/imu/data");
    }

    /// rcl's test_remap.cpp cases: first rule wins, node-specific rules, private names.
    #[test]
    fn rcl_remap_semantics() {
        // First matching __node and __ns rule wins.
        let r = rules(&["__node:=first", "__node:=second", "__ns:=/a", "__ns:=/b"]);
        let id = NodeIdentity::resolve("n", "/", &r).unwrap();
        assert_eq!((id.name.as_str(), id.namespace.as_str()), ("first", "/a"));
        // Node-specific: `Node1:__node:=…` does not rename Node2; a `__ns` rule for a node
        // matches the node's new name.
        let r = rules(&[
            "Node1:__node:=renamed",
            "renamed:__ns:=/x",
            "Node2:__ns:=/y",
        ]);
        let id = NodeIdentity::resolve("Node1", "/", &r).unwrap();
        assert_eq!(id.fully_qualified(), "/x/renamed");
        let id = NodeIdentity::resolve("Node2", "/ns", &r).unwrap();
        assert_eq!(id.fully_qualified(), "/y/Node2");
        let id = NodeIdentity::resolve("Node3", "/ns", &r).unwrap();
        assert_eq!(id.fully_qualified(), "/ns/Node3");
        // Private names, node-specific topic rules, services-only rules.
        let id = NodeIdentity::resolve("policy_node", "/robot", &[]).unwrap();
        let r = rules(&[
            "other:/cmd_vel:=/nope",
            "rosservice://cmd_vel:=/nope",
            "~/state:=/diag",
            "policy_node:cmd_vel:=/teleop/cmd_vel",
        ]);
        assert_eq!(id.expand("~").unwrap(), "/robot/policy_node");
        assert_eq!(id.expand("~/state").unwrap(), "/robot/policy_node/state");
        assert_eq!(id.resolve_topic("~/state", &r).unwrap(), "/diag");
        assert_eq!(id.resolve_topic("cmd_vel", &r).unwrap(), "/teleop/cmd_vel");
        assert_eq!(id.expand("{node}/x").unwrap(), "/robot/policy_node/x");
        // The first matching rule wins.
        let r = rules(&["/a:=/b", "/a:=/c"]);
        assert_eq!(id.resolve_topic("/a", &r).unwrap(), "/b");
    }

    #[test]
    fn bad_names_are_named() {
        assert!(NodeIdentity::resolve("1node", "/", &[]).is_err());
        assert_eq!(
            NodeIdentity::resolve("n", "", &[]).unwrap().namespace,
            "/",
            "empty = root"
        );
        assert_eq!(
            NodeIdentity::resolve("n", "robot", &[]).unwrap().namespace,
            "/robot"
        );
        let e = NodeIdentity::resolve("n", "/", &rules(&["__ns:=/a/"])).unwrap_err();
        assert_eq!(e, NameError::Namespace("/a/".into()));
        let id = NodeIdentity::resolve("n", "/", &[]).unwrap();
        for bad in ["", "/", "a//b", "a/", "/1x", "a b", "ä"] {
            let e = id.expand(bad).unwrap_err();
            assert!(e.to_string().contains(&format!("{bad:?}")), "{e}");
        }
    }

    #[test]
    fn parameter_file_node_patterns() {
        let fqn = "/reemc/policy_node";
        for yes in [
            "/**",
            "/**/policy_node",
            "/reemc/policy_node",
            "reemc/policy_node",
            "/reemc/*",
            "/*/policy_node",
            "/**/*",
        ] {
            assert!(node_pattern_matches(yes, fqn), "{yes}");
        }
        for no in ["policy_node", "/policy_node", "/*", "/reemc", "/other/**"] {
            assert!(!node_pattern_matches(no, fqn), "{no}");
        }
        assert!(node_pattern_matches("policy_node", "/policy_node"));
        assert!(node_pattern_matches("/**", "/policy_node"));
        assert!(node_pattern_matches("/**/policy_node", "/policy_node"));
    }
}
