//! The few facts the node reads from the robot's MJCF itself: the joints its actuators drive,
//! and the body tree (frames, hinge axes, sites) its kinematics come from.
//!
//! The contract's MJCF hash says which file a policy was trained on; the joint set says whether
//! the policy commands this robot's joints (a contract edited by hand can rename one and keep
//! the hash). Only the `<actuator>` section's `joint="…"` attributes are read: the project's
//! model writes one actuator element per joint, as MuJoCo requires.
//!
//! [`body_tree`] reads `<worldbody>`'s bodies: each body's `pos` and rotation (`quat`, `euler`
//! with the compiler's `angle` and `eulerseq`, or `axisangle`), its hinge joints' axes (from
//! the element or its `class` / `childclass` defaults) and its sites. `kinematics.rs` turns it
//! into forward kinematics; no number of the model is restated anywhere else.

use nalgebra::{UnitQuaternion, Vector3};
use std::collections::HashMap;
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
    #[error("MJCF {name}: {detail}")]
    Tree { name: String, detail: String },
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

/// A hinge (or slide) joint of a body: its name, type and axis in the body's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MjcfJoint {
    pub name: String,
    /// `hinge`, `slide`, `ball` or `free` (`<freejoint>` is `free`).
    pub kind: String,
    pub axis: Vector3<f64>,
}

/// A site on a body: its name and frame in the body's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MjcfSite {
    pub name: String,
    pub pos: Vector3<f64>,
    pub quat: UnitQuaternion<f64>,
}

/// A body of `<worldbody>`: its frame in its parent's frame, its joints and sites.
#[derive(Debug, Clone, PartialEq)]
pub struct MjcfBody {
    pub name: String,
    /// Index of the parent body in [`BodyTree::bodies`]; `None`: the world.
    pub parent: Option<usize>,
    pub pos: Vector3<f64>,
    pub quat: UnitQuaternion<f64>,
    pub joints: Vec<MjcfJoint>,
    pub sites: Vec<MjcfSite>,
}

/// Every body of `<worldbody>`, parents before children.
#[derive(Debug, Clone, PartialEq)]
pub struct BodyTree {
    pub bodies: Vec<MjcfBody>,
}

impl BodyTree {
    pub fn body(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// The body holding site `name`, and the site.
    pub fn site(&self, name: &str) -> Option<(usize, &MjcfSite)> {
        self.bodies
            .iter()
            .enumerate()
            .find_map(|(i, b)| b.sites.iter().find(|s| s.name == name).map(|s| (i, s)))
    }
}

/// One XML tag: `<name attrs>` (open), `<name attrs/>` (empty) or `</name>` (close).
#[derive(Debug)]
struct Tag<'a> {
    name: &'a str,
    attrs: HashMap<&'a str, &'a str>,
    kind: TagKind,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum TagKind {
    Start,
    End,
    Empty,
}

/// The tags of `xml` in order; comments, `<?…?>` and `<!…>` skipped.
fn tags(xml: &str) -> Result<Vec<Tag<'_>>, String> {
    let mut out = Vec::new();
    let mut rest = xml;
    while let Some(i) = rest.find('<') {
        rest = &rest[i..];
        if let Some(r) = rest.strip_prefix("<!--") {
            let e = r.find("-->").ok_or("a comment is not closed")?;
            rest = &r[e + 3..];
            continue;
        }
        let e = rest.find('>').ok_or("a tag is not closed")?;
        let inner = &rest[1..e];
        rest = &rest[e + 1..];
        if inner.starts_with('?') || inner.starts_with('!') {
            continue;
        }
        if let Some(name) = inner.strip_prefix('/') {
            out.push(Tag {
                name: name.trim(),
                attrs: HashMap::new(),
                kind: TagKind::End,
            });
            continue;
        }
        let (inner, empty) = match inner.strip_suffix('/') {
            Some(s) => (s, true),
            None => (inner, false),
        };
        let name_end = inner
            .find(|c: char| c.is_whitespace())
            .unwrap_or(inner.len());
        let name = &inner[..name_end];
        let mut attrs = HashMap::new();
        let mut a = inner[name_end..].trim_start();
        while !a.is_empty() {
            let eq = a
                .find('=')
                .ok_or_else(|| format!("<{name}>: an attribute without a value"))?;
            let key = a[..eq].trim();
            let v = a[eq + 1..].trim_start();
            let quote = v
                .chars()
                .next()
                .filter(|c| *c == '"' || *c == '\'')
                .ok_or_else(|| format!("<{name}>: attribute {key} is not quoted"))?;
            let close = v[1..]
                .find(quote)
                .ok_or_else(|| format!("<{name}>: attribute {key} is not closed"))?;
            attrs.insert(key, &v[1..1 + close]);
            a = v[close + 2..].trim_start();
        }
        out.push(Tag {
            name,
            attrs,
            kind: if empty {
                TagKind::Empty
            } else {
                TagKind::Start
            },
        });
    }
    Ok(out)
}

fn numbers<const N: usize>(v: &str, what: &str) -> Result<[f64; N], String> {
    let xs: Vec<f64> = v
        .split_whitespace()
        .map(|x| x.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("{what}=\"{v}\" is not numbers"))?;
    let xs: [f64; N] = xs
        .try_into()
        .map_err(|_| format!("{what}=\"{v}\": expected {N} numbers"))?;
    if xs.iter().any(|x| !x.is_finite()) {
        return Err(format!("{what}=\"{v}\" is not finite"));
    }
    Ok(xs)
}

/// The compiler settings a frame depends on.
#[derive(Debug, Clone)]
struct Compiler {
    degrees: bool,
    eulerseq: String,
}

/// A frame's rotation from `quat`, `euler` or `axisangle` (identity when none is given);
/// `xyaxes` and `zaxis` are not read and named as such.
fn rotation(
    attrs: &HashMap<&str, &str>,
    c: &Compiler,
    what: &str,
) -> Result<UnitQuaternion<f64>, String> {
    let angle = |a: f64| if c.degrees { a.to_radians() } else { a };
    for unsupported in ["xyaxes", "zaxis"] {
        if attrs.contains_key(unsupported) {
            return Err(format!(
                "{what}: orientation by {unsupported} is not read (use quat or euler)"
            ));
        }
    }
    if let Some(v) = attrs.get("quat") {
        let [w, x, y, z] = numbers::<4>(v, "quat")?;
        let q = nalgebra::Quaternion::new(w, x, y, z);
        if q.norm() < 1e-12 {
            return Err(format!("{what}: quat=\"{v}\" is zero"));
        }
        return Ok(UnitQuaternion::from_quaternion(q));
    }
    if let Some(v) = attrs.get("axisangle") {
        let [x, y, z, a] = numbers::<4>(v, "axisangle")?;
        let axis = nalgebra::Unit::try_new(Vector3::new(x, y, z), 1e-12)
            .ok_or_else(|| format!("{what}: axisangle=\"{v}\" has a zero axis"))?;
        return Ok(UnitQuaternion::from_axis_angle(&axis, angle(a)));
    }
    if let Some(v) = attrs.get("euler") {
        let e = numbers::<3>(v, "euler")?;
        let seq: Vec<char> = c.eulerseq.chars().collect();
        if seq.len() != 3 {
            return Err(format!(
                "compiler eulerseq=\"{}\" is not 3 axes",
                c.eulerseq
            ));
        }
        // MuJoCo: lowercase axes rotate with the frame (intrinsic, q = q1 q2 q3), uppercase
        // are the fixed axes (extrinsic, q = q3 q2 q1).
        let mut q = UnitQuaternion::identity();
        for (ax, a) in seq.iter().zip(e) {
            let axis = match ax.to_ascii_lowercase() {
                'x' => Vector3::x_axis(),
                'y' => Vector3::y_axis(),
                'z' => Vector3::z_axis(),
                other => return Err(format!("compiler eulerseq has axis {other:?}")),
            };
            let r = UnitQuaternion::from_axis_angle(&axis, angle(a));
            q = if ax.is_ascii_lowercase() {
                q * r
            } else {
                r * q
            };
        }
        return Ok(q);
    }
    Ok(UnitQuaternion::identity())
}

/// `<worldbody>`'s bodies with their frames, joints and sites.
pub fn body_tree(xml: &str, name: &str) -> Result<BodyTree, MjcfError> {
    body_tree_inner(xml).map_err(|detail| MjcfError::Tree {
        name: name.into(),
        detail,
    })
}

/// [`body_tree`] of a file.
pub fn body_tree_of(path: &Path) -> Result<BodyTree, MjcfError> {
    let name = path.display().to_string();
    let xml = std::fs::read_to_string(path).map_err(|error| MjcfError::Io {
        path: name.clone(),
        error,
    })?;
    body_tree(&xml, &name)
}

/// `<compiler>`'s angle unit and Euler sequence, and the joint attributes of each default
/// class (inherited from the enclosing class).
fn compiler_and_defaults(tags: &[Tag<'_>]) -> Result<(Compiler, JointDefaults), String> {
    let mut compiler = Compiler {
        degrees: true, // MuJoCo's default
        eulerseq: "xyz".into(),
    };
    // default classes: class -> joint attributes (inherited from the enclosing class)
    let mut joint_defaults: JointDefaults = HashMap::new();
    let mut class_stack: Vec<String> = Vec::new();
    let mut in_default = 0usize;
    for t in tags {
        match t.name {
            "compiler" if t.kind != TagKind::End => {
                if let Some(a) = t.attrs.get("angle") {
                    compiler.degrees = match *a {
                        "degree" => true,
                        "radian" => false,
                        other => return Err(format!("compiler angle=\"{other}\"")),
                    };
                }
                if let Some(s) = t.attrs.get("eulerseq") {
                    compiler.eulerseq = (*s).to_owned();
                }
            }
            "default" if t.kind == TagKind::Start => {
                in_default += 1;
                let parent = class_stack.last().cloned();
                let class = t.attrs.get("class").map_or("main", |c| *c).to_owned();
                let inherited = parent
                    .and_then(|p| joint_defaults.get(&p).cloned())
                    .unwrap_or_default();
                joint_defaults.insert(class.clone(), inherited);
                class_stack.push(class);
            }
            "default" if t.kind == TagKind::End => {
                in_default = in_default.saturating_sub(1);
                class_stack.pop();
            }
            "joint" if in_default > 0 => {
                let class = class_stack.last().cloned().unwrap_or_else(|| "main".into());
                let d = joint_defaults.entry(class).or_default();
                for (k, v) in &t.attrs {
                    d.insert((*k).to_owned(), (*v).to_owned());
                }
            }
            _ => {}
        }
    }
    Ok((compiler, joint_defaults))
}

/// A `<joint>` (or `<freejoint>`) tag, its attributes completed from its class's defaults.
fn joint(
    t: &Tag<'_>,
    class_here: &str,
    joint_defaults: &JointDefaults,
) -> Result<MjcfJoint, String> {
    let class = t
        .attrs
        .get("class")
        .map_or(class_here.to_owned(), |c| (*c).to_owned());
    let d = joint_defaults.get(&class).cloned().unwrap_or_default();
    let get = |k: &str| {
        t.attrs
            .get(k)
            .map(|v| (*v).to_owned())
            .or_else(|| d.get(k).cloned())
    };
    let jname = get("name").unwrap_or_default();
    let kind = if t.name == "freejoint" {
        "free".to_owned()
    } else {
        get("type").unwrap_or_else(|| "hinge".into())
    };
    let axis = get("axis")
        .map(|v| numbers::<3>(&v, "axis"))
        .transpose()?
        .unwrap_or([0.0, 0.0, 1.0]);
    let axis = Vector3::from(axis);
    let n = axis.norm();
    if n < 1e-12 {
        return Err(format!("joint {jname:?}: zero axis"));
    }
    Ok(MjcfJoint {
        name: jname,
        kind,
        axis: axis / n,
    })
}

/// Default class → joint attributes.
type JointDefaults = HashMap<String, HashMap<String, String>>;

fn body_tree_inner(xml: &str) -> Result<BodyTree, String> {
    let tags = tags(xml)?;
    let (compiler, joint_defaults) = compiler_and_defaults(&tags)?;
    let start = tags
        .iter()
        .position(|t| t.name == "worldbody" && t.kind == TagKind::Start)
        .ok_or("no <worldbody>")?;
    let mut bodies: Vec<MjcfBody> = Vec::new();
    // open bodies: (index, childclass in force inside)
    let mut stack: Vec<(usize, String)> = Vec::new();
    let top_class = "main".to_owned();
    for t in &tags[start + 1..] {
        let class_here = stack.last().map_or(&top_class, |(_, c)| c).clone();
        match (t.name, t.kind) {
            ("worldbody", TagKind::End) => break,
            ("body", TagKind::Start | TagKind::Empty) => {
                let bname = t.attrs.get("name").map_or("", |n| *n).to_owned();
                let what = format!("body {bname:?}");
                let pos = t
                    .attrs
                    .get("pos")
                    .map(|v| numbers::<3>(v, "pos"))
                    .transpose()?
                    .unwrap_or([0.0; 3]);
                let quat = rotation(&t.attrs, &compiler, &what)?;
                let child = t
                    .attrs
                    .get("childclass")
                    .map_or(class_here.clone(), |c| (*c).to_owned());
                bodies.push(MjcfBody {
                    name: bname,
                    parent: stack.last().map(|(i, _)| *i),
                    pos: Vector3::from(pos),
                    quat,
                    joints: Vec::new(),
                    sites: Vec::new(),
                });
                if t.kind == TagKind::Empty {
                    continue; // <body/>: no children
                }
                stack.push((bodies.len() - 1, child));
            }
            ("body", TagKind::End) => {
                stack.pop().ok_or("</body> without <body>")?;
            }
            ("joint" | "freejoint", TagKind::Start | TagKind::Empty) => {
                let Some((bi, _)) = stack.last() else {
                    return Err("a joint outside any body".into());
                };
                bodies[*bi]
                    .joints
                    .push(joint(t, &class_here, &joint_defaults)?);
            }
            ("site", TagKind::Start | TagKind::Empty) => {
                let Some((bi, _)) = stack.last() else {
                    continue; // a world site
                };
                let sname = t.attrs.get("name").map_or("", |n| *n).to_owned();
                let pos = t
                    .attrs
                    .get("pos")
                    .map(|v| numbers::<3>(v, "pos"))
                    .transpose()?
                    .unwrap_or([0.0; 3]);
                let quat = rotation(&t.attrs, &compiler, &format!("site {sname:?}"))?;
                bodies[*bi].sites.push(MjcfSite {
                    name: sname,
                    pos: Vector3::from(pos),
                    quat,
                });
            }
            _ => {}
        }
    }
    if !stack.is_empty() {
        return Err("a <body> is not closed".into());
    }
    if bodies.is_empty() {
        return Err("<worldbody> has no body".into());
    }
    Ok(BodyTree { bodies })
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
        let xml = include_str!("../../../sim_bridge/sim_bridge/model/reemc.xml");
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

    #[test]
    fn body_tree_of_the_project_model() {
        let xml = include_str!("../../../sim_bridge/sim_bridge/model/reemc.xml");
        let t = body_tree(xml, "reemc.xml").unwrap();
        let base = t.body("base_link").unwrap();
        assert_eq!(t.bodies[base].parent, None);
        assert_eq!(t.bodies[base].joints[0].kind, "free");
        // every actuated joint is a hinge about z (the `leg` class default), on its own body
        for j in actuated_joints(xml, "reemc.xml").unwrap() {
            let b = t
                .bodies
                .iter()
                .find(|b| b.joints.iter().any(|x| x.name == j))
                .unwrap_or_else(|| panic!("{j}"));
            let x = b.joints.iter().find(|x| x.name == j).unwrap();
            assert_eq!(x.kind, "hinge");
            assert_eq!(x.axis, Vector3::z());
        }
        let (b, site) = t.site("left_sole").unwrap();
        assert_eq!(t.bodies[b].name, "left_sole_link");
        assert_eq!(site.quat, UnitQuaternion::identity());
        let knee = &t.bodies[t.body("leg_left_4_link").unwrap()];
        assert_eq!(knee.pos, Vector3::new(0.3, 0.0, 0.0));
        assert_eq!(t.bodies[knee.parent.unwrap()].name, "leg_left_3_link");
    }

    #[test]
    fn body_tree_frames_classes_and_errors() {
        let xml = r#"<mujoco><compiler eulerseq="XYZ"/>
            <default><default class="a"><joint axis="1 0 0"/>
              <default class="b"><joint type="slide"/></default></default></default>
            <worldbody><body name="p" childclass="a" euler="0 0 90">
              <joint name="j1"/>
              <body name="c" quat="0 1 0 0" pos="1 2 3"><joint name="j2" class="b"/>
                <joint name="j3" axis="0 2 0"/><site name="s" axisangle="0 0 1 180"/></body>
              <body name="e"/>
            </body></worldbody></mujoco>"#;
        let t = body_tree(xml, "m").unwrap();
        assert_eq!(t.bodies.len(), 3);
        let p = &t.bodies[0];
        // degrees by default; 90 deg about z
        assert!((p.quat.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(p.joints[0].axis, Vector3::x());
        let c = &t.bodies[1];
        assert_eq!(c.parent, Some(0));
        assert_eq!(c.joints[0].kind, "slide");
        assert_eq!(c.joints[0].axis, Vector3::x(), "inherited from class a");
        assert_eq!(c.joints[1].axis, Vector3::y(), "normalised");
        assert!((c.sites[0].quat.angle() - std::f64::consts::PI).abs() < 1e-12);
        assert_eq!(t.bodies[2].parent, Some(0), "<body/> has no children");
        let e = body_tree(
            "<mujoco><worldbody><body xyaxes=\"1 0 0 0 1 0\"/></worldbody></mujoco>",
            "m",
        )
        .unwrap_err();
        assert!(e.to_string().contains("xyaxes"), "{e}");
        let e = body_tree(
            "<mujoco><worldbody><body pos=\"1 x 0\"></body></worldbody></mujoco>",
            "m",
        )
        .unwrap_err();
        assert!(e.to_string().contains("not numbers"), "{e}");
        let e = body_tree("<mujoco><worldbody><body></worldbody></mujoco>", "m").unwrap_err();
        assert!(e.to_string().contains("not closed"), "{e}");
        assert!(body_tree("<mujoco/>", "m")
            .unwrap_err()
            .to_string()
            .contains("worldbody"));
    }
}
