//! Node parameters: defaults, a ROS-style parameters YAML file, and `name=value` overrides.
//!
//! The YAML file has the ROS 2 layout, so the same file works with `ros2 run --params-file`:
//! ```yaml
//! policy_node:            # or /**, or the node's fully qualified name
//!   ros__parameters:
//!     policy_dir: weights/random_init
//!     mode: lockstep
//! ```

use crate::core::command::CommandParams;
use crate::core::contract::Contract;
use crate::core::excitation::ExcitationParams;
use crate::core::imu_check::{CheckMode, CheckParams, MountCheck, Soles};
use crate::core::imu_mount::ImuMount;
use crate::core::safety::SafetyParams;
use crate::core::trajectory::{ControllerMap, TrajectoryError};
use crate::runtime::realtime::RealtimeSettings;
use crate::runtime::ros_args::Remap;
use crate::runtime::ros_names::{NameError, NodeIdentity};
use crate::runtime::ros_params::ParamTable;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// Control loop timing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LoopMode {
    /// Absolute deadlines at the contract period; uses the newest sensor sample.
    Realtime,
    /// One tick per new JointState+Imu stamp pair; commands carry the sensor stamp.
    Lockstep,
}

/// What carries the node's messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TransportKind {
    /// ROS 2 over DDS (the default): `io/dds.rs`.
    Dds,
    /// ROS 1 (TCPROS, a rosmaster at `ROS_MASTER_URI`): `io/ros1.rs`.
    Ros1,
}

/// `mjcf_path`'s default: the MJCF the policy's contract names (`NodeConfig::mjcf_file`).
pub const MJCF_FROM_CONTRACT: &str = "contract";

/// Every node parameter (all are also declared as ROS parameters), in groups. A group is
/// flattened: the parameters keep their flat names (`imu_topic`, `stand_ramp_s`), each field
/// is named as its parameter, and the order of the groups is the order parameters are listed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NodeConfig {
    pub policy_dir: String,
    pub mode: LoopMode,
    /// `dds` (ROS 2) or `ros1` (the robot's own ROS 1 graph, no bridge).
    pub transport: TransportKind,
    pub use_sim_time: bool,
    pub node_name: String,
    pub namespace: String,
    #[serde(flatten)]
    pub topics: Topics,
    /// /policy/state rate (Hz); transitions are always published at once.
    pub state_rate_hz: f64,
    /// `sensor_timeout_s`, `stand_*`, `auto_walk`, the fall thresholds and `damping`: the
    /// core's own parameters, defined once there. `max_tilt_rad` and `min_base_height_m`
    /// negative = from the contract's `safety_hints` ([`NodeConfig::safety_for`]).
    #[serde(flatten)]
    pub safety: SafetyParams,
    #[serde(flatten)]
    pub command: CommandGroup,
    /// The robot's joint names; when non-empty the contract's joint set must equal it.
    pub expected_joints: Vec<String>,
    /// The robot's MJCF (`contract`: the file the contract names; `""`: none); when set its
    /// sha256 must equal the contract's `mjcf.sha256` and its
    /// actuated joints the contract's joint set.
    pub mjcf_path: String,
    #[serde(flatten)]
    pub realtime: RealtimeGroup,
    #[serde(flatten)]
    pub imu: ImuGroup,
    #[serde(flatten)]
    pub excitation: ExcitationGroup,
    #[serde(flatten)]
    pub estop: EstopGroup,
    #[serde(flatten)]
    pub targets: TargetGroup,

    /// `--ros-args -r` rules and the node they resolve names for; not parameters. Set by
    /// [`NodeConfig::resolve_topics`], kept by [`NodeConfig::set`].
    #[serde(skip)]
    pub names: Option<(NodeIdentity, Vec<Remap>)>,
}

/// The topics of the default profile (the e-stop's is in [`EstopGroup`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Topics {
    pub joint_states_topic: String,
    pub imu_topic: String,
    pub cmd_vel_topic: String,
    /// TwistStamped commands; empty = not subscribed.
    pub cmd_vel_stamped_topic: String,
    pub joint_commands_topic: String,
    pub publish_forward_commands: bool,
    pub forward_commands_topic: String,
    pub state_topic: String,
    pub observation_topic: String,
    pub action_topic: String,
    /// std_msgs/String: `walk`, `stop`, `reset`, `excite`.
    pub operator_topic: String,
    /// nav_msgs/Odometry whose pose z is the base height (fall check); empty = off.
    pub base_height_topic: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            joint_states_topic: "/joint_states".into(),
            imu_topic: "/imu/data".into(),
            cmd_vel_topic: "/cmd_vel".into(),
            cmd_vel_stamped_topic: "/cmd_vel_stamped".into(),
            joint_commands_topic: "/joint_commands".into(),
            publish_forward_commands: false,
            forward_commands_topic: "/leg_position_controller/commands".into(),
            state_topic: "/policy/state".into(),
            observation_topic: "/policy/observation".into(),
            action_topic: "/policy/action".into(),
            operator_topic: "/policy/operator".into(),
            base_height_topic: String::new(),
        }
    }
}

impl Topics {
    /// The topics that must be there have a name.
    pub fn check(&self) -> Result<(), ConfigError> {
        for (n, t) in [
            ("joint_states_topic", &self.joint_states_topic),
            ("imu_topic", &self.imu_topic),
            ("cmd_vel_topic", &self.cmd_vel_topic),
            ("joint_commands_topic", &self.joint_commands_topic),
            ("state_topic", &self.state_topic),
            ("observation_topic", &self.observation_topic),
            ("action_topic", &self.action_topic),
            ("operator_topic", &self.operator_topic),
        ] {
            if t.is_empty() {
                return Err(ConfigError::Invalid {
                    name: n.into(),
                    detail: "empty topic name".into(),
                });
            }
        }
        Ok(())
    }
}

/// The velocity command's filter (`command.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CommandGroup {
    pub cmd_timeout_s: f64,
    /// How far a TwistStamped's stamp may lead the node's clock (s).
    pub cmd_stamp_tolerance_s: f64,
    pub cmd_max_rate: Vec<f64>,
}

impl Default for CommandGroup {
    fn default() -> Self {
        CommandGroup {
            cmd_timeout_s: 0.5,
            cmd_stamp_tolerance_s: 0.1,
            cmd_max_rate: vec![1.0, 1.0, 2.0],
        }
    }
}

impl CommandGroup {
    /// The core's parameters (`cmd_max_rate` has 3 values: [`NodeConfig::validate`]).
    pub fn params(&self) -> CommandParams {
        let r = |i: usize| self.cmd_max_rate.get(i).copied().unwrap_or(f64::NAN);
        CommandParams {
            timeout_s: self.cmd_timeout_s,
            max_rate: [r(0), r(1), r(2)],
            stamp_tolerance_s: self.cmd_stamp_tolerance_s,
        }
    }
}

/// Real time (`realtime.rs`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RealtimeGroup {
    /// SCHED_FIFO priority 1..=99 of the control loop's thread; 0 = off.
    pub sched_fifo_priority: i64,
    /// CPUs the control loop's thread runs on; empty = any.
    pub cpu_affinity: Vec<i64>,
    /// Lock the node's memory (mlockall), so a page fault never stalls a tick.
    pub lock_memory: bool,
}

impl RealtimeGroup {
    /// The real-time settings asked for (checked).
    pub fn settings(&self) -> Result<RealtimeSettings, ConfigError> {
        RealtimeSettings::from_params(
            self.sched_fifo_priority,
            &self.cpu_affinity,
            self.lock_memory,
        )
        .map_err(|(name, detail)| ConfigError::Invalid {
            name: name.into(),
            detail,
        })
    }
}

/// The IMU's mount, its start-up check and its frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ImuGroup {
    /// The IMU frame's rotation in `base_link`: `[]` (it reports in `base_link`), `[roll,
    /// pitch, yaw]` (rad, URDF rpy) or `[x, y, z, w]`.
    pub imu_mount: Vec<f64>,
    /// The configured `imu_mount` against gravity from the legs once STANDING holds the default
    /// pose (`imu_check.rs`, needs `mjcf_path`): `check` refuses `walk` past the limit,
    /// `apply` corrects roll and pitch, `off`.
    pub imu_mount_check: CheckMode,
    /// Largest mount error `check` accepts (deg).
    pub imu_mount_check_limit_deg: f64,
    /// Gravity is averaged over this long (s) before the check decides.
    pub imu_mount_check_window_s: f64,
    /// The frame `imu_mount` is for: an IMU sample naming another `header.frame_id` refuses
    /// `walk` (gravity cannot show a yaw error of the mount; the frame can show a mix-up).
    /// Empty = not checked.
    pub imu_frame_id: String,
}

impl Default for ImuGroup {
    fn default() -> Self {
        ImuGroup {
            imu_mount: Vec::new(),
            imu_mount_check: CheckMode::Check,
            imu_mount_check_limit_deg: 2.0,
            imu_mount_check_window_s: 0.5,
            imu_frame_id: String::new(),
        }
    }
}

impl ImuGroup {
    /// The `imu_mount_check*` parameters.
    pub fn check_params(&self) -> CheckParams {
        CheckParams {
            mode: self.imu_mount_check,
            limit_rad: self.imu_mount_check_limit_deg.to_radians(),
            window_s: self.imu_mount_check_window_s,
        }
    }
}

/// The identification's excitation (`excitation.rs`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExcitationGroup {
    /// The excitation (`excite` on the operator topic) may be played.
    pub excitation_enabled: bool,
    /// Its peak offset of every leg joint (rad, at most 0.03).
    pub excitation_amplitude_rad: f64,
    /// Its length including both 1 s tapers (s).
    pub excitation_duration_s: f64,
}

impl Default for ExcitationGroup {
    fn default() -> Self {
        ExcitationGroup {
            excitation_enabled: false,
            excitation_amplitude_rad: crate::core::excitation::MAX_AMPLITUDE_RAD,
            excitation_duration_s: 12.0,
        }
    }
}

impl ExcitationGroup {
    pub fn params(&self) -> ExcitationParams {
        ExcitationParams {
            enabled: self.excitation_enabled,
            amplitude_rad: self.excitation_amplitude_rad,
            duration_s: self.excitation_duration_s,
        }
    }
}

/// The emergency stop.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EstopGroup {
    /// std_msgs/Bool; `true` = emergency stop: DAMPING at once, latched (an operator `reset`
    /// is refused while it stays true). Empty = not subscribed.
    pub estop_topic: String,
    /// The e-stop relay's heartbeat (s): no `estop_topic` sample for this long (none yet
    /// included) is a fault, as stale sensors are: no STANDING, and STANDING or WALKING →
    /// DAMPING. 0 = off (the relay only speaks on a change). Needs `estop_topic`.
    pub estop_timeout_s: f64,
}

/// Where the targets go and how fast they may move.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TargetGroup {
    /// Limit how fast targets move (per joint, `target_max_rate`). Off by default: training
    /// had no such limit, so on our stand-in it would only make the node's targets differ
    /// from the policy's (the parity tests); a real robot's profile (config/reemc_pal.yaml)
    /// turns it on.
    pub target_rate_limit: bool,
    /// rad/s: `[]` = the URDF velocity limits (`profiles/reemc_velocity_limits.yaml`), one
    /// value for every joint, or one per joint in policy order.
    pub target_max_rate: Vec<f64>,
    /// Position JointTrajectoryControllers and their joints: each gets
    /// trajectory_msgs/JointTrajectory on `/<controller>/command`. As ROS parameters:
    /// `controller_joints.<controller>`. Empty = none.
    pub controller_joints: BTreeMap<String, Vec<String>>,
}

impl TargetGroup {
    /// The JointTrajectoryControllers of `controller_joints`, checked against the policy.
    pub fn controllers(
        &self,
        policy_joints: &[String],
        control_period_s: f64,
    ) -> Result<ControllerMap, TrajectoryError> {
        let entries: Vec<(String, Vec<String>)> = self
            .controller_joints
            .iter()
            .map(|(c, j)| (c.clone(), j.clone()))
            .collect();
        ControllerMap::new(&entries, policy_joints, control_period_s)
    }
}

impl Default for NodeConfig {
    fn default() -> Self {
        NodeConfig {
            policy_dir: String::new(),
            mode: LoopMode::Realtime,
            transport: TransportKind::Dds,
            use_sim_time: false,
            node_name: "policy_node".into(),
            namespace: "/".into(),
            topics: Topics::default(),
            state_rate_hz: 10.0,
            safety: SafetyParams::NODE_DEFAULTS,
            command: CommandGroup::default(),
            expected_joints: Vec::new(),
            mjcf_path: MJCF_FROM_CONTRACT.into(),
            realtime: RealtimeGroup::default(),
            imu: ImuGroup::default(),
            excitation: ExcitationGroup::default(),
            estop: EstopGroup::default(),
            targets: TargetGroup::default(),
            names: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read parameters file {0}: {1}")]
    Io(String, std::io::Error),
    #[error("parameters file {file}: {detail}")]
    Yaml { file: String, detail: String },
    #[error("parameter override {0:?}: expected NAME=VALUE (or NAME:=VALUE)")]
    Override(String),
    #[error("parameter {name}: {detail}")]
    Invalid { name: String, detail: String },
}

impl NodeConfig {
    /// Parameters of this node from a ROS 2 parameters YAML text. Sections for `/**`, the node
    /// name and the fully qualified name are merged in that order.
    pub fn merge_yaml(&mut self, text: &str, file: &str) -> Result<(), ConfigError> {
        let yaml_err = |detail: String| ConfigError::Yaml {
            file: file.into(),
            detail,
        };
        let doc: serde_yaml::Value =
            serde_yaml::from_str(text).map_err(|e| yaml_err(e.to_string()))?;
        let map = doc
            .as_mapping()
            .ok_or_else(|| yaml_err("top level is not a mapping".into()))?;
        let fq = format!(
            "{}/{}",
            self.namespace.trim_end_matches('/'),
            self.node_name
        );
        let mut found = false;
        let node_name = self.node_name.clone();
        for key in ["/**", node_name.as_str(), fq.as_str()] {
            let Some(section) = map.get(key) else {
                continue;
            };
            let params = section
                .get("ros__parameters")
                .ok_or_else(|| yaml_err(format!("section {key:?} has no ros__parameters")))?;
            let params = params
                .as_mapping()
                .ok_or_else(|| yaml_err("ros__parameters is not a mapping".into()))?;
            for (k, v) in params {
                let name = k
                    .as_str()
                    .ok_or_else(|| yaml_err(format!("parameter name {k:?} is not a string")))?;
                self.set(name, v.clone())?;
            }
            found = true;
        }
        if !found {
            return Err(yaml_err(format!(
                "no section for /**, {} or {fq}",
                self.node_name
            )));
        }
        Ok(())
    }

    /// Apply one `NAME=VALUE` override; the value is parsed as YAML (`true`, `0.5`, `[1, 2]`).
    pub fn apply_override(&mut self, arg: &str) -> Result<(), ConfigError> {
        let (name, value) = arg
            .split_once(":=")
            .or_else(|| arg.split_once('='))
            .ok_or_else(|| ConfigError::Override(arg.into()))?;
        let v: serde_yaml::Value =
            serde_yaml::from_str(value).unwrap_or_else(|_| serde_yaml::Value::String(value.into()));
        self.set(name.trim(), v)
    }

    /// Set one parameter by name, type-checked.
    pub fn set(&mut self, name: &str, value: serde_yaml::Value) -> Result<(), ConfigError> {
        // A map parameter arrives flattened from ROS (`controller_joints.left_leg_controller`).
        if let Some(controller) = name.strip_prefix("controller_joints.") {
            let joints: Vec<String> =
                serde_yaml::from_value(value).map_err(|e| ConfigError::Invalid {
                    name: name.into(),
                    detail: format!("expected a list of joint names: {e}"),
                })?;
            self.targets
                .controller_joints
                .insert(controller.to_owned(), joints);
            return Ok(());
        }
        let mut map = match serde_yaml::to_value(&*self) {
            Ok(serde_yaml::Value::Mapping(m)) => m,
            _ => unreachable!("config serialises to a mapping"),
        };
        let key = serde_yaml::Value::String(name.into());
        if !map.contains_key(&key) {
            return Err(ConfigError::Invalid {
                name: name.into(),
                detail: "unknown parameter".into(),
            });
        }
        // Integers where floats are expected are fine (`stand_ramp_s: 2`).
        map.insert(key, value);
        let names = self.names.take();
        *self = serde_yaml::from_value(serde_yaml::Value::Mapping(map)).map_err(|e| {
            ConfigError::Invalid {
                name: name.into(),
                detail: e.to_string(),
            }
        })?;
        self.names = names;
        Ok(())
    }

    /// Checks that need no contract.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |name: &str, detail: String| {
            Err(ConfigError::Invalid {
                name: name.into(),
                detail,
            })
        };
        if self.policy_dir.is_empty() {
            return bad(
                "policy_dir",
                "not set (the folder with policy.json and policy.safetensors)".into(),
            );
        }
        for (n, v) in [
            ("sensor_timeout_s", self.safety.sensor_timeout_s),
            ("cmd_timeout_s", self.command.cmd_timeout_s),
            ("state_rate_hz", self.state_rate_hz),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(n, format!("must be finite and > 0, found {v}"));
            }
        }
        for (n, v) in [
            ("stand_ramp_s", self.safety.stand_ramp_s),
            ("stand_settle_s", self.safety.stand_settle_s),
            ("stand_snap_rad", self.safety.stand_snap_rad),
            ("cmd_stamp_tolerance_s", self.command.cmd_stamp_tolerance_s),
            ("estop_timeout_s", self.estop.estop_timeout_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(n, format!("must be finite and ≥ 0, found {v}"));
            }
        }
        if self.estop.estop_timeout_s > 0.0 && self.estop.estop_topic.is_empty() {
            return bad(
                "estop_timeout_s",
                "a heartbeat needs its topic: set estop_topic (or estop_timeout_s 0)".into(),
            );
        }
        if self.command.cmd_max_rate.len() != 3
            || self
                .command
                .cmd_max_rate
                .iter()
                .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return bad(
                "cmd_max_rate",
                format!(
                    "need 3 finite values > 0, found {:?}",
                    self.command.cmd_max_rate
                ),
            );
        }
        ImuMount::from_param(&self.imu.imu_mount).map_err(|e| ConfigError::Invalid {
            name: "imu_mount".into(),
            detail: e.to_string(),
        })?;
        self.excitation
            .params()
            .check()
            .map_err(|e| ConfigError::Invalid {
                name: "excitation".into(),
                detail: e,
            })?;
        self.imu
            .check_params()
            .check()
            .map_err(|e| ConfigError::Invalid {
                name: "imu_mount_check".into(),
                detail: e,
            })?;
        if self
            .targets
            .target_max_rate
            .iter()
            .any(|v| !(v.is_finite() && *v > 0.0))
        {
            return bad(
                "target_max_rate",
                format!(
                    "need finite rates > 0 (rad/s), found {:?}",
                    self.targets.target_max_rate
                ),
            );
        }
        self.realtime.settings()?;
        self.topics.check()?;
        Ok(())
    }

    /// Safety parameters, with the contract's hints where the config says "from contract"
    /// (a negative `max_tilt_rad` or `min_base_height_m`).
    pub fn safety_for(&self, contract: &Contract) -> SafetyParams {
        let hints = SafetyParams::from_contract(contract);
        let own = |v: f64, hint: f64| if v >= 0.0 { v } else { hint };
        SafetyParams {
            max_tilt_rad: own(self.safety.max_tilt_rad, hints.max_tilt_rad),
            min_base_height_m: own(self.safety.min_base_height_m, hints.min_base_height_m),
            ..self.safety
        }
    }

    /// The IMU mount check from the robot's MJCF (`None` when `imu_mount_check` is off).
    pub fn mount_check(
        &self,
        mjcf: &Path,
        policy_joints: &[String],
    ) -> Result<Option<MountCheck>, ConfigError> {
        let p = self.imu.check_params();
        if p.mode == CheckMode::Off {
            return Ok(None);
        }
        let invalid = |detail: String| ConfigError::Invalid {
            name: "imu_mount_check".into(),
            detail,
        };
        let tree = crate::core::mjcf::body_tree_of(mjcf).map_err(|e| invalid(e.to_string()))?;
        let soles = Soles::from_tree(&tree, policy_joints)
            .map_err(|e| invalid(format!("the legs' kinematics in {}: {e}", mjcf.display())))?;
        Ok(Some(MountCheck::new(p, soles)))
    }

    /// Whether the controller's clock is ROS time (sensor stamps in lockstep, `/clock` with
    /// `use_sim_time`) rather than the realtime loop's own, counted from its start.
    pub fn clock_is_ros_time(&self) -> bool {
        self.mode == LoopMode::Lockstep || self.use_sim_time
    }

    /// The robot's MJCF the node checks the policy against and takes the legs' kinematics
    /// from: `mjcf_path` resolved against `cwd`; `contract` (the default) is the file the
    /// contract names (`mjcf.file`, repository-relative), looked up from `cwd` and then from
    /// each folder above the policy's (not found: none, as `""`, and `main` says so); `""` =
    /// none.
    pub fn mjcf_file(
        &self,
        contract_file: &str,
        cwd: &Path,
        policy_dir: &Path,
    ) -> Option<std::path::PathBuf> {
        match self.mjcf_path.as_str() {
            "" => None,
            MJCF_FROM_CONTRACT => std::iter::once(cwd)
                .chain(policy_dir.ancestors())
                .map(|d| self.resolve(contract_file, d))
                .find(|p| p.is_file()),
            p => Some(self.resolve(p, cwd)),
        }
    }

    /// Resolve `policy_dir` / `mjcf_path` relative to `base` when they are relative.
    pub fn resolve(&self, field: &str, base: &Path) -> std::path::PathBuf {
        let p = Path::new(field);
        if p.is_absolute() {
            p.to_owned()
        } else {
            base.join(p)
        }
    }

    /// All parameters as (name, YAML value), for declaring them as ROS parameters; the map
    /// `controller_joints` as one `controller_joints.<controller>` each, as ROS flattens it.
    pub fn entries(&self) -> Vec<(String, serde_yaml::Value)> {
        let mut out: Vec<(String, serde_yaml::Value)> = match serde_yaml::to_value(self) {
            Ok(serde_yaml::Value::Mapping(m)) => m
                .into_iter()
                .filter_map(|(k, v)| Some((k.as_str()?.to_owned(), v)))
                .filter(|(k, _)| k != "controller_joints")
                .collect(),
            _ => Vec::new(),
        };
        for (c, joints) in &self.targets.controller_joints {
            out.push((
                format!("controller_joints.{c}"),
                serde_yaml::to_value(joints).unwrap_or_default(),
            ));
        }
        out
    }

    /// The values `--ros-args` gives this node (`--params-file`, `-p`), resolved for its fully
    /// qualified name as rclcpp does; returns how many sections matched.
    pub fn apply_ros_params(
        &mut self,
        table: &ParamTable,
        fqn: &str,
    ) -> Result<usize, ConfigError> {
        let (values, matched) = table.for_node(fqn);
        for (name, value) in values {
            // rclcpp's own parameters, which this node leaves to ROS.
            if name.starts_with("qos_overrides.") {
                continue;
            }
            self.set(&name, value)?;
        }
        Ok(matched)
    }

    /// Every topic parameter with its direction and type, in a fixed order.
    pub fn topics(&self) -> Vec<TopicUse> {
        let t =
            |param: &'static str, dir: &'static str, ty: &'static str, topic: &String| TopicUse {
                param,
                dir,
                ty,
                topic: topic.clone(),
            };
        let mut out = vec![
            t(
                "joint_states_topic",
                "in",
                "sensor_msgs/JointState",
                &self.topics.joint_states_topic,
            ),
            t("imu_topic", "in", "sensor_msgs/Imu", &self.topics.imu_topic),
            t(
                "cmd_vel_topic",
                "in",
                "geometry_msgs/Twist",
                &self.topics.cmd_vel_topic,
            ),
            t(
                "cmd_vel_stamped_topic",
                "in",
                "geometry_msgs/TwistStamped",
                &self.topics.cmd_vel_stamped_topic,
            ),
            t(
                "operator_topic",
                "in",
                "std_msgs/String",
                &self.topics.operator_topic,
            ),
            t(
                "estop_topic",
                "in",
                "std_msgs/Bool",
                &self.estop.estop_topic,
            ),
            t(
                "base_height_topic",
                "in",
                "nav_msgs/Odometry",
                &self.topics.base_height_topic,
            ),
            t(
                "joint_commands_topic",
                "out",
                "sensor_msgs/JointState",
                &self.topics.joint_commands_topic,
            ),
            t(
                "forward_commands_topic",
                "out",
                "std_msgs/Float64MultiArray",
                &self.topics.forward_commands_topic,
            ),
            t(
                "state_topic",
                "out",
                "std_msgs/String",
                &self.topics.state_topic,
            ),
            t(
                "observation_topic",
                "out",
                "std_msgs/Float32MultiArray",
                &self.topics.observation_topic,
            ),
            t(
                "action_topic",
                "out",
                "std_msgs/Float32MultiArray",
                &self.topics.action_topic,
            ),
        ];
        if !self.topics.publish_forward_commands {
            out.retain(|u| u.param != "forward_commands_topic");
        }
        out.retain(|u| !u.topic.is_empty());
        out
    }

    /// Resolve every topic parameter as the node will use it: expanded against the node's
    /// name and namespace and remapped by `-r` rules. Optional topics left empty stay off.
    pub fn resolve_topics(&mut self, id: &NodeIdentity, remaps: &[Remap]) -> Result<(), NameError> {
        self.names = Some((id.clone(), remaps.to_vec()));
        // Every topic parameter is named `*_topic`.
        for (name, value) in self.entries() {
            let (true, serde_yaml::Value::String(topic)) = (name.ends_with("_topic"), value) else {
                continue;
            };
            if !topic.is_empty() {
                let resolved = id.resolve_topic(&topic, remaps)?;
                self.set(&name, serde_yaml::Value::String(resolved))
                    .expect("a topic parameter takes a string");
            }
        }
        Ok(())
    }

    /// A topic name the parameters do not hold (a controller's `/<controller>/command`),
    /// resolved like the others; as given before [`NodeConfig::resolve_topics`].
    pub fn resolve_topic(&self, topic: &str) -> Result<String, NameError> {
        match &self.names {
            Some((id, remaps)) => id.resolve_topic(topic, remaps),
            None => Ok(topic.to_owned()),
        }
    }
}

/// One topic the node uses, for `--check` and the logs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicUse {
    pub param: &'static str,
    /// `in` or `out`.
    pub dir: &'static str,
    pub ty: &'static str,
    pub topic: String,
}

/// Which networks DDS may use (`ROS_AUTOMATIC_DISCOVERY_RANGE`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DiscoveryRange {
    /// Loopback only (the default).
    Localhost,
    /// All interfaces (to reach a real robot); only on explicit request.
    Subnet,
}

/// `ROS_AUTOMATIC_DISCOVERY_RANGE`: unset/empty/LOCALHOST → Localhost, SUBNET → Subnet. OFF and
/// SYSTEM_DEFAULT are treated as Localhost (never wider than asked). Anything else is an error.
pub fn discovery_range(var: Option<&str>) -> Result<DiscoveryRange, String> {
    match var.map(str::trim).unwrap_or("").to_ascii_uppercase().as_str() {
        "" | "LOCALHOST" | "OFF" | "SYSTEM_DEFAULT" => Ok(DiscoveryRange::Localhost),
        "SUBNET" => Ok(DiscoveryRange::Subnet),
        other => Err(format!(
            "ROS_AUTOMATIC_DISCOVERY_RANGE={other:?}: expected LOCALHOST, SUBNET, OFF or SYSTEM_DEFAULT"
        )),
    }
}

/// `ROS_DOMAIN_ID`: unset/empty → 0; must be an integer in 0..=232.
pub fn domain_id(var: Option<&str>) -> Result<u16, String> {
    match var.map(str::trim) {
        None | Some("") => Ok(0),
        Some(s) => match s.parse::<u16>() {
            Ok(d) if d <= 232 => Ok(d),
            _ => Err(format!(
                "ROS_DOMAIN_ID={s:?}: expected an integer in 0..=232"
            )),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::safety::DampingBehavior;

    #[test]
    fn controller_clock_is_ros_time_in_lockstep_and_with_sim_time() {
        let mut c = NodeConfig::default();
        assert!(
            !c.clock_is_ros_time(),
            "realtime on the wall clock counts from its start"
        );
        c.use_sim_time = true;
        assert!(c.clock_is_ros_time());
        c.use_sim_time = false;
        c.mode = LoopMode::Lockstep;
        assert!(c.clock_is_ros_time());
    }

    #[test]
    fn yaml_sections_and_overrides() {
        let mut c = NodeConfig::default();
        c.merge_yaml(
            "/**:\n  ros__parameters:\n    stand_ramp_s: 3\n    mode: lockstep\n\
             policy_node:\n  ros__parameters:\n    policy_dir: weights/x\n    stand_ramp_s: 1.5\n    cmd_max_rate: [0.5, 0.5, 1.0]\n",
            "p.yaml",
        )
        .unwrap();
        assert_eq!(c.mode, LoopMode::Lockstep);
        assert_eq!(c.safety.stand_ramp_s, 1.5, "node section after /**");
        assert_eq!(c.policy_dir, "weights/x");
        assert_eq!(c.command.cmd_max_rate, vec![0.5, 0.5, 1.0]);
        c.apply_override("use_sim_time:=true").unwrap();
        c.apply_override("auto_walk=false").unwrap();
        c.apply_override("damping=hold").unwrap();
        c.apply_override("cmd_vel_topic=/teleop/cmd_vel").unwrap();
        c.apply_override("expected_joints=[a, b]").unwrap();
        assert!(c.use_sim_time && !c.safety.auto_walk);
        assert_eq!(c.safety.damping, DampingBehavior::Hold);
        assert_eq!(c.topics.cmd_vel_topic, "/teleop/cmd_vel");
        assert_eq!(c.expected_joints, vec!["a", "b"]);
        c.validate().unwrap();
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut c = NodeConfig::default();
        let e = c.apply_override("stand_ramp=2").unwrap_err().to_string();
        assert!(e.contains("stand_ramp") && e.contains("unknown"), "{e}");
        let e = c
            .apply_override("stand_ramp_s=fast")
            .unwrap_err()
            .to_string();
        assert!(e.contains("stand_ramp_s"), "{e}");
        assert!(c.apply_override("mode=sometimes").is_err());
        let mut rt = NodeConfig {
            policy_dir: "x".into(),
            ..NodeConfig::default()
        };
        rt.apply_override("sched_fifo_priority=100").unwrap();
        let e = rt.validate().unwrap_err().to_string();
        assert!(e.contains("sched_fifo_priority"), "{e}");
        rt.apply_override("sched_fifo_priority=80").unwrap();
        rt.apply_override("cpu_affinity=[1, 1]").unwrap();
        let e = rt.validate().unwrap_err().to_string();
        assert!(e.contains("cpu_affinity"), "{e}");
        rt.apply_override("cpu_affinity=[1]").unwrap();
        rt.apply_override("lock_memory=true").unwrap();
        let s = rt.realtime.settings().unwrap();
        assert_eq!(
            (s.sched_fifo_priority, s.cpu_affinity, s.lock_memory),
            (80, vec![1], true)
        );
        assert!(c.apply_override("no_equals_sign").is_err());
        assert!(c.validate().unwrap_err().to_string().contains("policy_dir"));
        c.policy_dir = "x".into();
        c.safety.sensor_timeout_s = 0.0;
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("sensor_timeout_s"));
        let e = NodeConfig::default()
            .merge_yaml("other_node:\n  ros__parameters: {}\n", "f.yaml")
            .unwrap_err();
        assert!(e.to_string().contains("no section"), "{e}");
        assert!(NodeConfig::default().merge_yaml("[1, 2", "f.yaml").is_err());
    }

    /// The shipped example file names every parameter with its default value.
    #[test]
    fn shipped_params_file_is_complete_and_default() {
        let text = include_str!("../../config/policy_node.yaml");
        let mut c = NodeConfig::default();
        c.merge_yaml(text, "policy_node.yaml").unwrap();
        let want = NodeConfig {
            policy_dir: "weights/random_init".into(),
            mode: LoopMode::Lockstep,
            ..NodeConfig::default()
        };
        assert_eq!(c, want);
        let listed: Vec<&str> = text
            .lines()
            .filter_map(|l| l.trim_start().split_once(':').map(|(k, _)| k))
            .collect();
        for (k, _) in NodeConfig::default().entries() {
            assert!(
                listed.contains(&k.as_str()),
                "{k} missing from config/policy_node.yaml"
            );
        }
    }

    /// The PAL profile loads both ways (our --params-file and ROS's), names PAL's topics,
    /// the flipped imu_link mount and the two leg controllers covering the policy's joints.
    #[test]
    fn pal_profile() {
        let text = include_str!("../../config/reemc_pal.yaml");
        let mut a = NodeConfig::default();
        a.merge_yaml(text, "reemc_pal.yaml").unwrap();
        let mut b = NodeConfig::default();
        let mut table = ParamTable::default();
        table.add_yaml(text, "reemc_pal.yaml").unwrap();
        assert_eq!(b.apply_ros_params(&table, "/reemc/policy_node").unwrap(), 1);
        assert_eq!(a, b);
        a.validate().unwrap();
        assert_eq!(a.topics.imu_topic, "/base_imu");
        assert_eq!(a.topics.joint_states_topic, "/joint_states");
        let m = ImuMount::from_param(&a.imu.imu_mount).unwrap();
        let q = m.quaternion_xyzw();
        assert!((q[0].abs() - 1.0).abs() < 1e-12, "rpy (pi, 0, 0): {q:?}");
        let names = crate::test_support::leg_joint_names();
        let map = a.targets.controllers(&names, 0.02).unwrap();
        assert_eq!(
            map.topics(),
            [
                "/left_leg_controller/command",
                "/right_leg_controller/command"
            ]
        );
        assert_eq!(a.expected_joints, names);
        assert_eq!(a.estop.estop_topic, "/policy/estop");
        assert!(
            a.estop.estop_timeout_s > 0.0,
            "the PAL profile watches its e-stop relay"
        );
        assert!(a.targets.target_rate_limit && a.targets.target_max_rate.is_empty());
        // the IMU mount check runs on the robot's profile: it needs the model, and the path
        // names the repository's own MJCF (relative to the root, where the node runs)
        assert_eq!(
            a.imu.imu_mount_check,
            crate::core::imu_check::CheckMode::Check
        );
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        assert_eq!(a.mjcf_path, MJCF_FROM_CONTRACT);
        let v2 = root.join("weights/reemc_walk_v2");
        let file = a
            .mjcf_file(
                "sim_bridge/sim_bridge/model/reemc_feet_only.xml",
                Path::new("/"),
                &v2,
            )
            .expect("an MJCF");
        assert!(file.is_file(), "{}", file.display());
    }

    #[test]
    fn env_vars() {
        assert_eq!(domain_id(None), Ok(0));
        assert_eq!(domain_id(Some("7")), Ok(7));
        assert!(domain_id(Some("233")).is_err());
        assert!(domain_id(Some("x")).is_err());
        assert_eq!(discovery_range(None), Ok(DiscoveryRange::Localhost));
        assert_eq!(
            discovery_range(Some("localhost")),
            Ok(DiscoveryRange::Localhost)
        );
        assert_eq!(discovery_range(Some("OFF")), Ok(DiscoveryRange::Localhost));
        assert_eq!(discovery_range(Some("SUBNET")), Ok(DiscoveryRange::Subnet));
        assert!(discovery_range(Some("WAN")).is_err());
    }

    #[test]
    fn entries_cover_every_parameter() {
        let e = NodeConfig::default().entries();
        assert!(e.iter().any(|(k, _)| k == "policy_dir"));
        assert!(e.iter().any(|(k, _)| k == "cmd_max_rate"));
        assert!(e.iter().any(|(k, _)| k == "cmd_stamp_tolerance_s"));
        assert!(e.iter().any(|(k, _)| k == "transport"));
        assert_eq!(e.len(), 47, "controller_joints is empty: no entry");
        let mut c = NodeConfig::default();
        c.set(
            "controller_joints.left_leg_controller",
            serde_yaml::from_str("[a, b]").unwrap(),
        )
        .unwrap();
        assert!(c.entries().contains(&(
            "controller_joints.left_leg_controller".into(),
            serde_yaml::from_str("[a, b]").unwrap()
        )));
    }

    /// `--ros-args` parameters and remaps on top of the node's own: the issue's command line.
    #[test]
    fn ros_args_parameters_and_remapped_topics() {
        use crate::runtime::ros_args::parse;
        let ros = parse([
            "policy_node",
            "--ros-args",
            "-p",
            "policy_dir:=weights/reemc_walk_v1",
            "-p",
            "controller_joints.left_leg_controller:=[leg_left_1_joint]",
            "-p",
            "imu_mount:=[3.141592653589793, 0.0, 0.0]",
            "-r",
            "/imu/data:=/base_imu",
            "-r",
            "__ns:=/reemc",
            "-r",
            "policy/state:=state",
        ])
        .unwrap();
        let mut c = NodeConfig::default();
        let id = NodeIdentity::resolve(&c.node_name, &c.namespace, &ros.remaps).unwrap();
        assert_eq!(id.fully_qualified(), "/reemc/policy_node");
        let table = ParamTable::from_sources(&ros.params, |_| unreachable!()).unwrap();
        assert_eq!(
            c.apply_ros_params(&table, &id.fully_qualified()).unwrap(),
            1
        );
        assert_eq!(c.policy_dir, "weights/reemc_walk_v1");
        assert_eq!(c.imu.imu_mount.len(), 3);
        assert_eq!(
            c.targets.controller_joints["left_leg_controller"],
            ["leg_left_1_joint"]
        );
        c.topics.state_topic = "policy/state".into();
        c.resolve_topics(&id, &ros.remaps).unwrap();
        assert_eq!(c.topics.imu_topic, "/base_imu");
        assert_eq!(
            c.topics.joint_states_topic, "/joint_states",
            "absolute names stay"
        );
        assert_eq!(
            c.topics.state_topic, "/reemc/state",
            "relative names go into the namespace"
        );
        assert_eq!(c.estop.estop_topic, "", "off stays off");
        let listed: Vec<String> = c.topics().into_iter().map(|t| t.topic).collect();
        assert!(listed.contains(&"/base_imu".to_string()));
        assert!(!listed.contains(&String::new()));
        c.imu.imu_mount = vec![1.0, 2.0];
        assert!(c.validate().unwrap_err().to_string().contains("imu_mount"));
        c.imu.imu_mount.clear();
        c.targets.target_max_rate = vec![0.0];
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("target_max_rate"));
    }
}
