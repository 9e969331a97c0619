//! Parameter values from `--params-file` files and `-p` rules, resolved for one node as rcl and
//! rclcpp do it:
//!
//! * a file is `node_key: {ros__parameters: {...}}`; keys above `ros__parameters` nest as
//!   namespaces (`robot: {policy_node: {ros__parameters: …}}` is `/robot/policy_node`); maps
//!   inside `ros__parameters` flatten to dotted names (`a: {b: 1}` is `a.b`);
//! * every source writes into one table of node sections in command-line order: a section seen
//!   again is updated in place, a `-p` rule without a node goes to `/**`;
//! * the node takes every section whose key matches its fully qualified name
//!   ([`node_pattern_matches`]), in the table's order, later values winning.

use crate::runtime::ros_args::ParamSource;
use crate::runtime::ros_names::node_pattern_matches;
use serde_yaml::Value;
use std::path::Path;

/// Why parameter sources cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    // Not a `source`: the OS error is in the message, so a printed chain shows it once.
    #[error("--params-file {file}: {error}")]
    Read { file: String, error: std::io::Error },
    #[error("--params-file {file}: {detail}")]
    Yaml { file: String, detail: String },
    #[error("-p {name}:={value}: the value is not YAML: {detail}")]
    Value {
        name: String,
        value: String,
        detail: String,
    },
}

/// rcl's parameter table: node sections in first-seen order, each with its parameters in
/// first-seen order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ParamTable {
    sections: Vec<(String, Vec<(String, Value)>)>,
}

impl ParamTable {
    /// Read every source in order (`read` loads a file; pass `std::fs::read_to_string`).
    pub fn from_sources(
        sources: &[ParamSource],
        read: impl Fn(&Path) -> std::io::Result<String>,
    ) -> Result<Self, ParamsError> {
        let mut t = ParamTable::default();
        for s in sources {
            match s {
                ParamSource::File(f) => {
                    let file = f.display().to_string();
                    let text = read(f).map_err(|error| ParamsError::Read {
                        file: file.clone(),
                        error,
                    })?;
                    t.add_yaml(&text, &file)?;
                }
                ParamSource::Rule { node, name, value } => {
                    let v: Value = serde_yaml::from_str(value).map_err(|e| ParamsError::Value {
                        name: name.clone(),
                        value: value.clone(),
                        detail: e.to_string(),
                    })?;
                    t.set(node.as_deref().unwrap_or("/**"), name, v);
                }
            }
        }
        Ok(t)
    }

    /// Add one parameters file's text.
    pub fn add_yaml(&mut self, text: &str, file: &str) -> Result<(), ParamsError> {
        let err = |detail: String| ParamsError::Yaml {
            file: file.to_owned(),
            detail,
        };
        let doc: Value = serde_yaml::from_str(text).map_err(|e| err(e.to_string()))?;
        let Value::Mapping(top) = doc else {
            return Err(err("top level is not a mapping of node names".into()));
        };
        self.add_nodes(&top, "", &err)
    }

    fn add_nodes(
        &mut self,
        map: &serde_yaml::Mapping,
        prefix: &str,
        err: &dyn Fn(String) -> ParamsError,
    ) -> Result<(), ParamsError> {
        for (k, v) in map {
            let key = k
                .as_str()
                .ok_or_else(|| err(format!("node name {k:?} is not a string")))?;
            let Value::Mapping(inner) = v else {
                return Err(err(format!(
                    "{prefix}{key}: expected ros__parameters or a nested node name"
                )));
            };
            if key == "ros__parameters" {
                if prefix.is_empty() {
                    return Err(err("ros__parameters without a node name above it".into()));
                }
                let node = prefix.trim_end_matches('/').to_owned();
                let mut flat = Vec::new();
                flatten(inner, "", &mut flat, err)?;
                for (name, value) in flat {
                    self.set(&node, &name, value);
                }
            } else {
                self.add_nodes(inner, &format!("{prefix}{key}/"), err)?;
            }
        }
        Ok(())
    }

    /// Set one value in a node's section (created at the end when new).
    pub fn set(&mut self, node: &str, name: &str, value: Value) {
        // rclcpp puts a leading '/' on keys that lack one; `//**` from a nested `/**` is `/**`.
        let node = format!("/{}", node.trim_start_matches('/'));
        let i = match self.sections.iter().position(|(n, _)| *n == node) {
            Some(i) => i,
            None => {
                self.sections.push((node, Vec::new()));
                self.sections.len() - 1
            }
        };
        let params = &mut self.sections[i].1;
        match params.iter_mut().find(|(n, _)| n == name) {
            Some(slot) => slot.1 = value,
            None => params.push((name.to_owned(), value)),
        }
    }

    /// The values for the node `fqn`, in the order to apply them (a name may repeat; the last
    /// one wins), and how many sections matched.
    pub fn for_node(&self, fqn: &str) -> (Vec<(String, Value)>, usize) {
        let mut out = Vec::new();
        let mut matched = 0;
        for (key, params) in &self.sections {
            if node_pattern_matches(key, fqn) {
                matched += 1;
                out.extend(params.iter().cloned());
            }
        }
        (out, matched)
    }

    /// The section keys, for messages ("no section for /reemc/policy_node among […]").
    pub fn node_keys(&self) -> Vec<&str> {
        self.sections.iter().map(|(k, _)| k.as_str()).collect()
    }
}

/// `a: {b: 1, c: [2]}` → `a.b = 1`, `a.c = [2]`. Sequences are values (ROS arrays).
fn flatten(
    map: &serde_yaml::Mapping,
    prefix: &str,
    out: &mut Vec<(String, Value)>,
    err: &dyn Fn(String) -> ParamsError,
) -> Result<(), ParamsError> {
    for (k, v) in map {
        let key = match k {
            Value::String(s) => s.clone(),
            // `1: x` is a valid YAML key; rcl reads keys as strings.
            Value::Number(n) => n.to_string(),
            Value::Bool(b) => b.to_string(),
            _ => return Err(err(format!("parameter name {k:?} is not a string"))),
        };
        let name = format!("{prefix}{key}");
        match v {
            Value::Mapping(m) => flatten(m, &format!("{name}."), out, err)?,
            _ => out.push((name, v.clone())),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn files(
        map: &'static [(&'static str, &'static str)],
    ) -> impl Fn(&Path) -> std::io::Result<String> {
        move |p: &Path| {
            map.iter()
                .find(|(n, _)| Path::new(n) == p)
                .map(|(_, t)| t.to_string())
                .ok_or_else(|| std::io::Error::from(std::io::ErrorKind::NotFound))
        }
    }

    fn rule(node: Option<&str>, name: &str, value: &str) -> ParamSource {
        ParamSource::Rule {
            node: node.map(Into::into),
            name: name.into(),
            value: value.into(),
        }
    }

    fn get(v: &[(String, Value)], name: &str) -> Option<Value> {
        v.iter()
            .rev()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.clone())
    }

    /// The layout ROS's "Understanding parameters" tutorial dumps (`ros2 param dump`), a
    /// launch file's `/**` and a namespaced node with nested names.
    #[test]
    fn files_rules_and_wildcards() {
        const F: &[(&str, &str)] = &[
            (
                "a.yaml",
                "/**:\n  ros__parameters:\n    use_sim_time: false\n    stand_ramp_s: 1.0\n\
                 /reemc/policy_node:\n  ros__parameters:\n    stand_ramp_s: 3.0\n    imu:\n      mount_rpy: [3.14159, 0, 0]\n\
                 policy_node:\n  ros__parameters:\n    stand_ramp_s: 9.0\n",
            ),
            (
                "b.yaml",
                "reemc:\n  policy_node:\n    ros__parameters:\n      auto_walk: false\n\
                 /**:\n  ros__parameters:\n    use_sim_time: true\n",
            ),
        ];
        let t = ParamTable::from_sources(
            &[
                ParamSource::File("a.yaml".into()),
                rule(None, "mode", "lockstep"),
                ParamSource::File(PathBuf::from("b.yaml")),
                rule(Some("policy_node"), "auto_walk", "true"),
            ],
            files(F),
        )
        .unwrap();
        assert_eq!(
            t.node_keys(),
            ["/**", "/reemc/policy_node", "/policy_node"],
            "b.yaml's nested reemc/policy_node is a.yaml's section; -p node: is /policy_node"
        );
        let (v, matched) = t.for_node("/reemc/policy_node");
        assert_eq!(matched, 2);
        assert_eq!(get(&v, "stand_ramp_s"), Some(3.0.into()));
        assert_eq!(
            get(&v, "use_sim_time"),
            Some(true.into()),
            "b.yaml updated /**"
        );
        assert_eq!(get(&v, "mode"), Some("lockstep".into()));
        assert_eq!(
            get(&v, "auto_walk"),
            Some(false.into()),
            "-p policy_node: is root only"
        );
        assert!(
            get(&v, "imu.mount_rpy").is_some(),
            "nested maps flatten to dots"
        );
        // The same table for the node in the root namespace.
        let (v, matched) = t.for_node("/policy_node");
        assert_eq!(matched, 2);
        assert_eq!(get(&v, "stand_ramp_s"), Some(9.0.into()));
        assert_eq!(get(&v, "auto_walk"), Some(true.into()));
    }

    /// rcl's quirk, kept: a `-p` rule updates the `/**` section where it already is, so a
    /// node-specific section later in the table still wins over it.
    #[test]
    fn rule_goes_into_the_existing_wildcard_section() {
        const F: &[(&str, &str)] = &[(
            "f.yaml",
            "/**:\n  ros__parameters:\n    a: 1\n/n:\n  ros__parameters:\n    a: 2\n",
        )];
        let t = ParamTable::from_sources(
            &[ParamSource::File("f.yaml".into()), rule(None, "a", "3")],
            files(F),
        )
        .unwrap();
        assert_eq!(get(&t.for_node("/n").0, "a"), Some(2.into()));
        assert_eq!(get(&t.for_node("/m").0, "a"), Some(3.into()));
    }

    #[test]
    fn errors_name_the_file_or_rule() {
        let e = ParamTable::from_sources(&[ParamSource::File("nope.yaml".into())], files(&[]))
            .unwrap_err();
        assert!(e.to_string().contains("nope.yaml"), "{e}");
        for (text, want) in [
            ("[1, 2]", "not a mapping"),
            ("n:\n  ros__parameters: 3\n", "ros__parameters"),
            ("ros__parameters:\n  a: 1\n", "without a node name"),
            ("n: {ros__parameters: {a: 1}\n", "f.yaml"),
        ] {
            let e = ParamTable::default().add_yaml(text, "f.yaml").unwrap_err();
            assert!(e.to_string().contains(want), "{text:?}: {e}");
        }
        let e = ParamTable::from_sources(&[rule(None, "a", "[1, 2")], files(&[])).unwrap_err();
        assert!(e.to_string().contains("-p a:=[1, 2"), "{e}");
        // No matching section is not an error (as in ROS): the caller may warn.
        let t = ParamTable::from_sources(&[rule(Some("other"), "a", "1")], files(&[])).unwrap();
        assert_eq!(t.for_node("/policy_node").1, 0);
    }
}
