//! The policy contract (`docs/CONTRACT.md`): `policy.json` + `policy.safetensors`.
//!
//! [`Policy::load`] reads both files, bounded in size, and validates everything the contract
//! lists; every failure is a [`ContractError`] that names the field and the values that
//! disagree. Nothing in the node restates a fact of the contract: joint names and order, limits,
//! default pose, scales, period, gait timing and command ranges all come from here.

use safetensors::{Dtype, SafeTensors};
use serde::Deserialize;
use sha2::{Digest, Sha256};
use std::collections::{BTreeSet, HashSet};
use std::io::Read;
use std::path::{Path, PathBuf};

/// `policy.json` must not be larger than this (contract: ≤ 1 MiB).
pub const MAX_JSON_BYTES: u64 = 1 << 20;
/// `policy.safetensors` must not be larger than this (contract: ≤ 16 MiB).
pub const MAX_WEIGHTS_BYTES: u64 = 16 << 20;
/// The `format` string of a policy contract.
pub const FORMAT: &str = "reemc-walk-policy";
/// The only `format_version` this node understands.
pub const FORMAT_VERSION: u64 = 1;

/// Why a contract was refused.
#[derive(Debug, thiserror::Error)]
pub enum ContractError {
    // Not a `source`: the OS error is in the message, so a printed chain shows it once.
    #[error("cannot read {path}: {error}")]
    Io {
        path: PathBuf,
        error: std::io::Error,
    },
    #[error("{path} is {size} bytes, over the contract's limit of {limit} bytes")]
    TooLarge {
        path: PathBuf,
        size: u64,
        limit: u64,
    },
    #[error("{path}: invalid JSON at `{field}`: {detail}")]
    Json {
        path: PathBuf,
        field: String,
        detail: String,
    },
    #[error("{path}: not a valid safetensors file: {detail}")]
    Safetensors { path: PathBuf, detail: String },
    #[error("contract field `{field}`: {detail}")]
    Invalid { field: String, detail: String },
    #[error(
        "joint set mismatch between the contract and the robot: missing from the contract {missing:?}, \
         not on the robot {unexpected:?}"
    )]
    JointSet {
        missing: Vec<String>,
        unexpected: Vec<String>,
    },
    #[error("MJCF hash mismatch: contract `mjcf.sha256` = {contract}, {path} has {actual}")]
    MjcfHash {
        path: PathBuf,
        contract: String,
        actual: String,
    },
}

fn invalid(field: impl Into<String>, detail: impl Into<String>) -> ContractError {
    ContractError::Invalid {
        field: field.into(),
        detail: detail.into(),
    }
}

// ---------------------------------------------------------------------------------------------
// policy.json, as written (serde). Extra fields are allowed (comments, descriptions).

#[derive(Debug, Clone, Deserialize)]
struct RawContract {
    format: String,
    format_version: u64,
    name: String,
    mjcf: RawMjcf,
    control_period_s: f64,
    joints: Vec<JointSpec>,
    action: RawAction,
    gait_clock: RawGait,
    commands: RawCommands,
    observation: RawObservation,
    network: RawNetwork,
    #[serde(default)]
    safety_hints: Option<SafetyHints>,
}

#[derive(Debug, Clone, Deserialize)]
struct RawMjcf {
    file: String,
    sha256: String,
}

#[derive(Debug, Clone, Deserialize)]
struct RawAction {
    size: usize,
    transform: String,
}

#[derive(Debug, Clone, Deserialize)]
struct RawGait {
    double_support_s: f64,
    single_support_s: f64,
    cycle_s: f64,
}

#[derive(Debug, Clone, Deserialize)]
struct RawCommands {
    names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    scale: Vec<f64>,
}

#[derive(Debug, Clone, Deserialize)]
struct RawObservation {
    size: usize,
    segments: Vec<RawSegment>,
    normalizer: RawNormalizer,
}

#[derive(Debug, Clone, Deserialize)]
struct RawSegment {
    name: String,
    size: usize,
    scale: Vec<f64>,
    #[serde(default)]
    offset: Option<String>,
}

#[derive(Debug, Clone, Deserialize)]
struct RawNormalizer {
    mean: String,
    std: String,
}

#[derive(Debug, Clone, Deserialize)]
struct RawNetwork {
    input_size: usize,
    hidden_sizes: Vec<usize>,
    output_size: usize,
    activation: String,
    layers: Vec<String>,
}

// ---------------------------------------------------------------------------------------------
// The validated contract.

/// One joint of the policy, in policy order.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct JointSpec {
    pub name: String,
    pub default: f64,
    pub lower: f64,
    pub upper: f64,
    pub action_scale: f64,
    pub kp: f64,
    pub kd: f64,
    pub effort_limit: f64,
    /// Optional: the contract lists it, but an exporter may leave it out.
    #[serde(default)]
    pub velocity_limit: Option<f64>,
}

/// Gait clock timing (seconds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GaitSpec {
    pub double_support_s: f64,
    pub single_support_s: f64,
    pub cycle_s: f64,
}

/// Command ranges and observation scaling, in the order `vx, vy, yaw_rate`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandSpec {
    pub lower: [f64; 3],
    pub upper: [f64; 3],
    pub scale: [f64; 3],
}

/// What one observation segment holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SegmentKind {
    YawRate,
    ProjectedGravity,
    Command,
    JointPos,
    JointVel,
    LastAction,
    Clock,
}

impl SegmentKind {
    fn from_name(name: &str) -> Option<Self> {
        Some(match name {
            "yaw_rate" => SegmentKind::YawRate,
            "projected_gravity" => SegmentKind::ProjectedGravity,
            "command" => SegmentKind::Command,
            "joint_pos" => SegmentKind::JointPos,
            "joint_vel" => SegmentKind::JointVel,
            "last_action" => SegmentKind::LastAction,
            "clock" => SegmentKind::Clock,
            _ => return None,
        })
    }

    /// The size this segment must have for a robot with `joints` policy joints.
    fn expected_size(self, joints: usize) -> usize {
        match self {
            SegmentKind::YawRate => 1,
            SegmentKind::ProjectedGravity | SegmentKind::Command => 3,
            SegmentKind::JointPos | SegmentKind::JointVel | SegmentKind::LastAction => joints,
            SegmentKind::Clock => 2,
        }
    }
}

/// One observation segment: `value = scale * (raw - offset)`.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    pub kind: SegmentKind,
    pub name: String,
    /// First index in the observation vector.
    pub start: usize,
    pub size: usize,
    /// One scale per element (a length-1 list in the file is broadcast).
    pub scale: Vec<f64>,
    /// Subtract the joint default pose first (`"offset": "default"`).
    pub offset_default: bool,
}

/// Training-time termination thresholds, used as fall-detection defaults.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct SafetyHints {
    pub min_base_height_m: f64,
    pub max_tilt_rad: f64,
}

/// A validated `policy.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct Contract {
    pub name: String,
    pub mjcf_file: String,
    pub mjcf_sha256: String,
    pub control_period_s: f64,
    /// In policy order.
    pub joints: Vec<JointSpec>,
    pub gait: GaitSpec,
    pub commands: CommandSpec,
    pub observation_size: usize,
    pub segments: Vec<Segment>,
    pub normalizer_mean: String,
    pub normalizer_std: String,
    pub input_size: usize,
    pub hidden_sizes: Vec<usize>,
    pub output_size: usize,
    pub layers: Vec<String>,
    pub safety_hints: Option<SafetyHints>,
}

impl Contract {
    /// Parse and validate `policy.json` text. `path` is only used in messages.
    pub fn from_json(text: &str, path: &Path) -> Result<Contract, ContractError> {
        let de = &mut serde_json::Deserializer::from_str(text);
        let raw: RawContract =
            serde_path_to_error::deserialize(de).map_err(|e| ContractError::Json {
                path: path.to_owned(),
                field: e.path().to_string(),
                detail: e.inner().to_string(),
            })?;
        Self::validate(raw)
    }

    /// Read (≤ [`MAX_JSON_BYTES`]) and validate a `policy.json` file.
    pub fn load(path: &Path) -> Result<Contract, ContractError> {
        let bytes = read_bounded(path, MAX_JSON_BYTES)?;
        let text = String::from_utf8(bytes).map_err(|e| ContractError::Json {
            path: path.to_owned(),
            field: ".".into(),
            detail: format!("not UTF-8: {e}"),
        })?;
        Self::from_json(&text, path)
    }

    /// Every section in turn; the first problem found is the error.
    fn validate(raw: RawContract) -> Result<Contract, ContractError> {
        if raw.format != FORMAT {
            return Err(invalid(
                "format",
                format!("expected {FORMAT:?}, found {:?}", raw.format),
            ));
        }
        if raw.format_version != FORMAT_VERSION {
            return Err(invalid(
                "format_version",
                format!(
                    "this node reads version {FORMAT_VERSION}, the file is version {}",
                    raw.format_version
                ),
            ));
        }
        finite_pos("control_period_s", raw.control_period_s)?;
        check_joints(&raw.joints)?;
        let n = raw.joints.len();
        check_action(&raw.action, n)?;
        let gait = gait_spec(&raw.gait_clock)?;
        let commands = command_spec(&raw.commands)?;
        let o = &raw.observation;
        let segments = segments(o, n, &commands)?;
        let net = &raw.network;
        check_network(net, o.size, n)?;
        check_safety_hints(raw.safety_hints.as_ref())?;
        check_mjcf_digest(&raw.mjcf.sha256)?;

        Ok(Contract {
            name: raw.name,
            mjcf_file: raw.mjcf.file,
            mjcf_sha256: raw.mjcf.sha256.to_ascii_lowercase(),
            control_period_s: raw.control_period_s,
            joints: raw.joints,
            gait,
            commands,
            observation_size: o.size,
            segments,
            normalizer_mean: o.normalizer.mean.clone(),
            normalizer_std: o.normalizer.std.clone(),
            input_size: net.input_size,
            hidden_sizes: net.hidden_sizes.clone(),
            output_size: net.output_size,
            layers: net.layers.clone(),
            safety_hints: raw.safety_hints,
        })
    }

    /// Joint names in policy order.
    pub fn joint_names(&self) -> impl DoubleEndedIterator<Item = &str> + ExactSizeIterator {
        self.joints.iter().map(|j| j.name.as_str())
    }

    /// The segment of a kind (always present in a validated contract).
    pub fn segment(&self, kind: SegmentKind) -> &Segment {
        self.segments
            .iter()
            .find(|s| s.kind == kind)
            .expect("validated contract has every segment")
    }

    /// Refuse a robot whose joint set differs from the contract's (names compared as sets).
    pub fn check_joint_set<'a>(
        &self,
        robot: impl IntoIterator<Item = &'a str>,
    ) -> Result<(), ContractError> {
        let robot: BTreeSet<&str> = robot.into_iter().collect();
        let ours: BTreeSet<&str> = self.joint_names().collect();
        let missing: Vec<String> = robot.difference(&ours).map(|s| s.to_string()).collect();
        let unexpected: Vec<String> = ours.difference(&robot).map(|s| s.to_string()).collect();
        if missing.is_empty() && unexpected.is_empty() {
            Ok(())
        } else {
            Err(ContractError::JointSet {
                missing,
                unexpected,
            })
        }
    }

    /// Refuse a robot model whose file hash differs from the one the policy was trained on.
    pub fn check_mjcf(&self, model_path: &Path) -> Result<(), ContractError> {
        let bytes = read_bounded(model_path, 64 << 20)?;
        let actual = hex(&Sha256::digest(&bytes));
        if actual != self.mjcf_sha256 {
            return Err(ContractError::MjcfHash {
                path: model_path.to_owned(),
                contract: self.mjcf_sha256.clone(),
                actual,
            });
        }
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// One check per section of policy.json.

/// Joints: named, unique, finite, limits ordered around the default, positive scales.
fn check_joints(joints: &[JointSpec]) -> Result<(), ContractError> {
    if joints.is_empty() {
        return Err(invalid("joints", "no joints"));
    }
    let mut seen = HashSet::new();
    for (i, j) in joints.iter().enumerate() {
        let f = |k: &str| format!("joints[{i}] ({}).{k}", j.name);
        if j.name.is_empty() {
            return Err(invalid(format!("joints[{i}].name"), "empty joint name"));
        }
        if !seen.insert(j.name.as_str()) {
            return Err(invalid(
                format!("joints[{i}].name"),
                format!("duplicate joint name {:?}", j.name),
            ));
        }
        for (k, v) in [
            ("default", j.default),
            ("lower", j.lower),
            ("upper", j.upper),
            ("action_scale", j.action_scale),
            ("kp", j.kp),
            ("kd", j.kd),
            ("effort_limit", j.effort_limit),
            ("velocity_limit", j.velocity_limit.unwrap_or(1.0)),
        ] {
            if !v.is_finite() {
                return Err(invalid(f(k), format!("not finite: {v}")));
            }
        }
        if j.lower >= j.upper {
            return Err(invalid(
                f("lower"),
                format!("lower {} is not below upper {}", j.lower, j.upper),
            ));
        }
        if !(j.lower..=j.upper).contains(&j.default) {
            return Err(invalid(
                f("default"),
                format!("default {} outside [{}, {}]", j.default, j.lower, j.upper),
            ));
        }
        for (k, v) in [
            ("action_scale", j.action_scale),
            ("velocity_limit", j.velocity_limit.unwrap_or(1.0)),
        ] {
            if v <= 0.0 {
                return Err(invalid(f(k), format!("must be > 0, found {v}")));
            }
        }
        for (k, v) in [("kp", j.kp), ("kd", j.kd), ("effort_limit", j.effort_limit)] {
            if v < 0.0 {
                return Err(invalid(f(k), format!("must be ≥ 0, found {v}")));
            }
        }
    }
    Ok(())
}

/// The action: `tanh_mean`, one per joint.
fn check_action(action: &RawAction, n: usize) -> Result<(), ContractError> {
    // Action.
    if action.transform != "tanh_mean" {
        return Err(invalid(
            "action.transform",
            format!(
                "only \"tanh_mean\" is supported, found {:?}",
                action.transform
            ),
        ));
    }
    if action.size != n {
        return Err(invalid(
            "action.size",
            format!("{} but the contract has {n} joints", action.size),
        ));
    }

    Ok(())
}

/// The gait clock: `cycle_s = 2 × (double + single support)`.
fn gait_spec(g: &RawGait) -> Result<GaitSpec, ContractError> {
    if !(g.double_support_s.is_finite() && g.double_support_s >= 0.0) {
        return Err(invalid(
            "gait_clock.double_support_s",
            format!("must be finite and ≥ 0, found {}", g.double_support_s),
        ));
    }
    finite_pos("gait_clock.single_support_s", g.single_support_s)?;
    finite_pos("gait_clock.cycle_s", g.cycle_s)?;
    let expect_cycle = 2.0 * (g.double_support_s + g.single_support_s);
    if (g.cycle_s - expect_cycle).abs() > 1e-9 * expect_cycle.max(1.0) {
        return Err(invalid(
            "gait_clock.cycle_s",
            format!(
                "{} ≠ 2 × (double_support_s {} + single_support_s {}) = {expect_cycle}",
                g.cycle_s, g.double_support_s, g.single_support_s
            ),
        ));
    }

    Ok(GaitSpec {
        double_support_s: g.double_support_s,
        single_support_s: g.single_support_s,
        cycle_s: g.cycle_s,
    })
}

/// Commands: `vx, vy, yaw_rate`, finite, each range containing 0.
fn command_spec(c: &RawCommands) -> Result<CommandSpec, ContractError> {
    let want_names = ["vx", "vy", "yaw_rate"];
    if c.names != want_names {
        return Err(invalid(
            "commands.names",
            format!("expected {want_names:?}, found {:?}", c.names),
        ));
    }
    let arr3 = |field: &str, v: &[f64]| -> Result<[f64; 3], ContractError> {
        let a: [f64; 3] = v
            .try_into()
            .map_err(|_| invalid(field, format!("expected 3 values, found {}", v.len())))?;
        if let Some(x) = a.iter().find(|x| !x.is_finite()) {
            return Err(invalid(field, format!("not finite: {x}")));
        }
        Ok(a)
    };
    let commands = CommandSpec {
        lower: arr3("commands.lower", &c.lower)?,
        upper: arr3("commands.upper", &c.upper)?,
        scale: arr3("commands.scale", &c.scale)?,
    };
    for i in 0..3 {
        if !(commands.lower[i] <= 0.0 && 0.0 <= commands.upper[i]) {
            return Err(invalid(
                format!("commands.lower/upper[{i}] ({})", want_names[i]),
                format!(
                    "range [{}, {}] must contain 0",
                    commands.lower[i], commands.upper[i]
                ),
            ));
        }
    }

    Ok(commands)
}

/// The observation: every segment once, each of its kind's size, scales and offsets valid,
/// the command's scale the commands' own, the sizes summing to `size`.
fn segments(
    o: &RawObservation,
    n: usize,
    commands: &CommandSpec,
) -> Result<Vec<Segment>, ContractError> {
    let mut segments = Vec::with_capacity(o.segments.len());
    let mut kinds = HashSet::new();
    let mut start = 0;
    for (i, s) in o.segments.iter().enumerate() {
        let seg = segment(i, s, start, n, commands, &mut kinds)?;
        start += seg.size;
        segments.push(seg);
    }
    for k in [
        SegmentKind::YawRate,
        SegmentKind::ProjectedGravity,
        SegmentKind::Command,
        SegmentKind::JointPos,
        SegmentKind::JointVel,
        SegmentKind::LastAction,
        SegmentKind::Clock,
    ] {
        if !kinds.contains(&k) {
            return Err(invalid(
                "observation.segments",
                format!("missing segment {k:?}"),
            ));
        }
    }
    if start != o.size {
        return Err(invalid(
            "observation.size",
            format!("{} but the segments sum to {start}", o.size),
        ));
    }

    Ok(segments)
}

/// Segment `i`, starting at `start`; `kinds` are those seen before it.
fn segment(
    i: usize,
    s: &RawSegment,
    start: usize,
    n: usize,
    commands: &CommandSpec,
    kinds: &mut HashSet<SegmentKind>,
) -> Result<Segment, ContractError> {
    let field = format!("observation.segments[{i}] ({})", s.name);
    let kind = SegmentKind::from_name(&s.name)
        .ok_or_else(|| invalid(&field, format!("unknown segment name {:?}", s.name)))?;
    if !kinds.insert(kind) {
        return Err(invalid(&field, "segment appears twice"));
    }
    let want = kind.expected_size(n);
    if s.size != want {
        return Err(invalid(
            format!("{field}.size"),
            format!("expected {want}, found {}", s.size),
        ));
    }
    let scale = match s.scale.len() {
        1 => vec![s.scale[0]; s.size],
        l if l == s.size => s.scale.clone(),
        l => {
            return Err(invalid(
                format!("{field}.scale"),
                format!("length {l}, expected 1 or {}", s.size),
            ))
        }
    };
    if let Some(x) = scale.iter().find(|x| !x.is_finite()) {
        return Err(invalid(
            format!("{field}.scale"),
            format!("not finite: {x}"),
        ));
    }
    let offset_default = match s.offset.as_deref() {
        None => false,
        Some("default") if kind == SegmentKind::JointPos => true,
        Some(other) => {
            return Err(invalid(
                format!("{field}.offset"),
                format!("unsupported offset {other:?}"),
            ))
        }
    };
    if kind == SegmentKind::Command && scale != commands.scale {
        return Err(invalid(
            format!("{field}.scale"),
            format!(
                "{scale:?} disagrees with commands.scale {:?}",
                commands.scale
            ),
        ));
    }
    Ok(Segment {
        kind,
        name: s.name.clone(),
        start,
        size: s.size,
        scale,
        offset_default,
    })
}

/// The network: its input the observation, its output the joints, SiLU, named layers.
fn check_network(net: &RawNetwork, observation_size: usize, n: usize) -> Result<(), ContractError> {
    if net.input_size != observation_size {
        return Err(invalid(
            "network.input_size",
            format!("{} ≠ observation.size {}", net.input_size, observation_size),
        ));
    }
    if net.output_size != n {
        return Err(invalid(
            "network.output_size",
            format!("{} ≠ {n} joints", net.output_size),
        ));
    }
    if net.activation != "silu" {
        return Err(invalid(
            "network.activation",
            format!("only \"silu\" is supported, found {:?}", net.activation),
        ));
    }
    if net.hidden_sizes.contains(&0) {
        return Err(invalid(
            "network.hidden_sizes",
            format!("zero-width layer in {:?}", net.hidden_sizes),
        ));
    }
    if net.layers.len() != net.hidden_sizes.len() + 1 {
        return Err(invalid(
            "network.layers",
            format!(
                "{} layer names for {} hidden layers + output (expected {})",
                net.layers.len(),
                net.hidden_sizes.len(),
                net.hidden_sizes.len() + 1
            ),
        ));
    }
    if net.layers.iter().collect::<HashSet<_>>().len() != net.layers.len() {
        return Err(invalid(
            "network.layers",
            format!("duplicate layer name in {:?}", net.layers),
        ));
    }
    Ok(())
}

fn check_safety_hints(hints: Option<&SafetyHints>) -> Result<(), ContractError> {
    if let Some(h) = hints {
        finite_pos("safety_hints.max_tilt_rad", h.max_tilt_rad)?;
        if !h.min_base_height_m.is_finite() {
            return Err(invalid("safety_hints.min_base_height_m", "not finite"));
        }
    }
    Ok(())
}

fn check_mjcf_digest(sha256: &str) -> Result<(), ContractError> {
    if sha256.len() != 64 || !sha256.bytes().all(|b| b.is_ascii_hexdigit()) {
        return Err(invalid(
            "mjcf.sha256",
            format!("not a 64-digit hex digest: {sha256:?}"),
        ));
    }
    Ok(())
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn finite_pos(field: &str, v: f64) -> Result<(), ContractError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and > 0, found {v}")))
    }
}

/// Read a whole file, refusing it (without reading it all) when it is over `limit` bytes.
pub fn read_bounded(path: &Path, limit: u64) -> Result<Vec<u8>, ContractError> {
    let io = |error| ContractError::Io {
        path: path.to_owned(),
        error,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let size = file.metadata().map_err(io)?.len();
    if size > limit {
        return Err(ContractError::TooLarge {
            path: path.to_owned(),
            size,
            limit,
        });
    }
    let mut buf = Vec::with_capacity(size as usize);
    // `take` also bounds a file that grows between `metadata` and `read`.
    file.take(limit + 1).read_to_end(&mut buf).map_err(io)?;
    if buf.len() as u64 > limit {
        return Err(ContractError::TooLarge {
            path: path.to_owned(),
            size: buf.len() as u64,
            limit,
        });
    }
    Ok(buf)
}

// ---------------------------------------------------------------------------------------------
// Weights.

/// One dense layer: `y = x @ kernel + bias`, `kernel` stored row-major `[in, out]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Dense {
    pub name: String,
    pub inputs: usize,
    pub outputs: usize,
    /// Row-major `[in, out]`: element (i, o) at `i * outputs + o`.
    pub kernel: Vec<f32>,
    pub bias: Vec<f32>,
}

/// The validated tensors of `policy.safetensors`.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    pub obs_mean: Vec<f32>,
    pub obs_std: Vec<f32>,
    pub layers: Vec<Dense>,
}

impl Weights {
    /// Parse and validate safetensors bytes against a contract. `path` is used in messages.
    pub fn from_bytes(
        bytes: &[u8],
        contract: &Contract,
        path: &Path,
    ) -> Result<Weights, ContractError> {
        let st = SafeTensors::deserialize(bytes).map_err(|e| ContractError::Safetensors {
            path: path.to_owned(),
            detail: e.to_string(),
        })?;
        let tensor = |name: &str, shape: &[usize]| -> Result<Vec<f32>, ContractError> {
            let field = format!("tensor {name}");
            let t = st.tensor(name).map_err(|_| {
                invalid(
                    &field,
                    format!(
                        "missing from {} (has {:?})",
                        path.display(),
                        sorted(st.names())
                    ),
                )
            })?;
            if t.dtype() != Dtype::F32 {
                return Err(invalid(
                    &field,
                    format!("dtype {:?}, expected F32", t.dtype()),
                ));
            }
            if t.shape() != shape {
                return Err(invalid(
                    &field,
                    format!("shape {:?}, expected {shape:?}", t.shape()),
                ));
            }
            let v: Vec<f32> = t
                .data()
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            if let Some((i, x)) = v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
                return Err(invalid(&field, format!("element {i} is not finite: {x}")));
            }
            Ok(v)
        };
        let obs_mean = tensor(&contract.normalizer_mean, &[contract.input_size])?;
        let obs_std = tensor(&contract.normalizer_std, &[contract.input_size])?;
        if let Some((i, s)) = obs_std.iter().enumerate().find(|(_, s)| **s <= 0.0) {
            return Err(invalid(
                format!("tensor {}", contract.normalizer_std),
                format!("element {i} is {s}, must be > 0"),
            ));
        }
        let mut sizes = vec![contract.input_size];
        sizes.extend(&contract.hidden_sizes);
        sizes.push(contract.output_size);
        let mut layers = Vec::with_capacity(contract.layers.len());
        for (l, name) in contract.layers.iter().enumerate() {
            let (i, o) = (sizes[l], sizes[l + 1]);
            layers.push(Dense {
                name: name.clone(),
                inputs: i,
                outputs: o,
                kernel: tensor(&format!("{name}.kernel"), &[i, o])?,
                bias: tensor(&format!("{name}.bias"), &[o])?,
            });
        }
        Ok(Weights {
            obs_mean,
            obs_std,
            layers,
        })
    }

    /// Read (≤ [`MAX_WEIGHTS_BYTES`]) and validate `policy.safetensors`.
    pub fn load(path: &Path, contract: &Contract) -> Result<Weights, ContractError> {
        let bytes = read_bounded(path, MAX_WEIGHTS_BYTES)?;
        Self::from_bytes(&bytes, contract, path)
    }
}

fn sorted(mut v: Vec<&String>) -> Vec<&String> {
    v.sort();
    v
}

/// A validated contract with its weights.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    pub contract: Contract,
    pub weights: Weights,
}

impl Policy {
    /// Load `<dir>/policy.json` and `<dir>/policy.safetensors`.
    pub fn load(dir: &Path) -> Result<Policy, ContractError> {
        let contract = Contract::load(&dir.join("policy.json"))?;
        let weights = Weights::load(&dir.join("policy.safetensors"), &contract)?;
        Ok(Policy { contract, weights })
    }
}

// ---------------------------------------------------------------------------------------------
// Test vectors.

/// `test_vectors.json`: observations and the actions/targets the training code computed.
#[derive(Debug, Clone, Deserialize)]
pub struct TestVectors {
    pub obs: Vec<Vec<f32>>,
    pub action: Vec<Vec<f32>>,
    #[serde(default)]
    pub target: Vec<Vec<f64>>,
    pub tolerance: f64,
    #[serde(default)]
    pub computed_by: String,
}

impl TestVectors {
    pub fn load(path: &Path) -> Result<TestVectors, ContractError> {
        let bytes = read_bounded(path, 64 << 20)?;
        let de = &mut serde_json::Deserializer::from_slice(&bytes);
        serde_path_to_error::deserialize(de).map_err(|e| ContractError::Json {
            path: path.to_owned(),
            field: e.path().to_string(),
            detail: e.inner().to_string(),
        })
    }
}
