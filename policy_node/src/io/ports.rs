//! The node's ports, whatever carries them: each topic it reads and writes is written once here
//! ([`inputs`], [`outputs`]); what an arriving message does to the controller ([`Router`],
//! through [`Inbox`]); and the messages a tick sends. A transport ([`Transport`]: `dds.rs`)
//! only moves these messages, so a second transport is one new file beside it.

use crate::core::command::{CommandError, RefusalLog};
use crate::core::estop_log::EstopLog;
use crate::core::excitation;
use crate::core::payload;
use crate::core::safety::{Operator, Request};
use crate::core::tick::{Controller, Status, TickReport};
use crate::core::trajectory::ControllerMap;
use crate::runtime::config::{LoopMode, NodeConfig};
use crate::runtime::inbox::Inbox;
use crate::runtime::realtime::InForce;
use crate::runtime::schedule::LoopStats;
use anyhow::Result;
use log::{debug, error, info, warn};
use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::{Twist, TwistStamped};
use msgs::nav_msgs::Odometry;
use msgs::rosgraph_msgs::Clock;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::{Bool, Float32MultiArray, Float64MultiArray, Header, MultiArrayLayout};
use msgs::trajectory_msgs::JointTrajectory;
use serde::Serialize;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// How a port's messages are delivered (each transport maps it to its own QoS).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Sensors and velocity commands: the newest counts, a lost sample is replaced.
    Sensor,
    /// Operator requests: every one, in order.
    Reliable,
    /// The emergency stop: every sample kept until the loop reads it (no edge lost).
    Estop,
    /// Targets out: reliable, only the newest matters.
    Command,
    /// State and debug topics out.
    Debug,
}

/// What a subscription carries. The order of the variants is the order a drain takes them
/// ([`Router::drain`] says why).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum InKind {
    Clock,
    Operator,
    Estop,
    Cmd,
    CmdStamped,
    JointStates,
    Imu,
    BaseHeight,
}

impl InKind {
    /// The ROS message type, `(package, type)`.
    pub fn ty(self) -> (&'static str, &'static str) {
        match self {
            InKind::Clock => ("rosgraph_msgs", "Clock"),
            InKind::Operator => ("std_msgs", "String"),
            InKind::Estop => ("std_msgs", "Bool"),
            InKind::Cmd => ("geometry_msgs", "Twist"),
            InKind::CmdStamped => ("geometry_msgs", "TwistStamped"),
            InKind::JointStates => ("sensor_msgs", "JointState"),
            InKind::Imu => ("sensor_msgs", "Imu"),
            InKind::BaseHeight => ("nav_msgs", "Odometry"),
        }
    }

    pub fn delivery(self) -> Delivery {
        match self {
            InKind::Operator => Delivery::Reliable,
            // Reliable and deep: an emergency stop must not be a best-effort sample, nor one
            // dropped from a full history.
            InKind::Estop => Delivery::Estop,
            _ => Delivery::Sensor,
        }
    }
}

/// One subscription: what it carries and its topic (resolved: remaps and namespace applied).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InPort {
    pub kind: InKind,
    pub topic: String,
}

/// Every subscription `cfg` asks for, in drain order. An empty topic name (or a switch off)
/// means none.
pub fn inputs(cfg: &NodeConfig) -> Vec<InPort> {
    let all = [
        // Our own /clock reader with the right type (ros2-client's built-in one declares
        // builtin_interfaces/Time, which a strict peer such as Cyclone does not match).
        (InKind::Clock, if cfg.use_sim_time { "/clock" } else { "" }),
        (InKind::Operator, cfg.topics.operator_topic.as_str()),
        (InKind::Estop, cfg.estop.estop_topic.as_str()),
        (InKind::Cmd, cfg.topics.cmd_vel_topic.as_str()),
        (
            InKind::CmdStamped,
            cfg.topics.cmd_vel_stamped_topic.as_str(),
        ),
        (InKind::JointStates, cfg.topics.joint_states_topic.as_str()),
        (InKind::Imu, cfg.topics.imu_topic.as_str()),
        (InKind::BaseHeight, cfg.topics.base_height_topic.as_str()),
    ];
    all.into_iter()
        .filter(|(_, topic)| !topic.is_empty())
        .map(|(kind, topic)| InPort {
            kind,
            topic: topic.to_owned(),
        })
        .collect()
}

/// A message that arrived, decoded into the node's message types.
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    Clock(Clock),
    Operator(msgs::std_msgs::String),
    Estop(Bool),
    Cmd(Twist),
    CmdStamped(TwistStamped),
    JointStates(JointState),
    Imu(Imu),
    /// Boxed: an Odometry is twice the size of any other message here.
    BaseHeight(Box<Odometry>),
}

/// What a publisher sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OutKind {
    JointCommands,
    /// A JointTrajectoryController's `command` (its index in the controller map).
    Trajectory(usize),
    Forward,
    State,
    Observation,
    Action,
}

impl OutKind {
    pub fn ty(self) -> (&'static str, &'static str) {
        match self {
            OutKind::JointCommands => ("sensor_msgs", "JointState"),
            OutKind::Trajectory(_) => ("trajectory_msgs", "JointTrajectory"),
            OutKind::Forward => ("std_msgs", "Float64MultiArray"),
            OutKind::State => ("std_msgs", "String"),
            OutKind::Observation | OutKind::Action => ("std_msgs", "Float32MultiArray"),
        }
    }

    pub fn delivery(self) -> Delivery {
        match self {
            OutKind::JointCommands | OutKind::Trajectory(_) | OutKind::Forward => Delivery::Command,
            OutKind::State | OutKind::Observation | OutKind::Action => Delivery::Debug,
        }
    }
}

/// One publisher: what it sends and its topic (resolved).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutPort {
    pub kind: OutKind,
    pub topic: String,
}

/// Every publisher of `cfg`: one JointTrajectory publisher per controller of `controllers`,
/// then `/joint_commands`, the forward commands (when on), the state, observation and action
/// (the parameters' check refuses an empty name for these).
pub fn outputs(cfg: &NodeConfig, controllers: &ControllerMap) -> Result<Vec<OutPort>> {
    let mut out = Vec::new();
    for (i, topic) in controllers.topics().into_iter().enumerate() {
        let topic = cfg.resolve_topic(&topic)?;
        info!("publishing trajectory_msgs/JointTrajectory on {topic}");
        out.push(OutPort {
            kind: OutKind::Trajectory(i),
            topic,
        });
    }
    let fixed = [
        (
            OutKind::JointCommands,
            cfg.topics.joint_commands_topic.as_str(),
        ),
        (OutKind::Forward, cfg.topics.forward_commands_topic.as_str()),
        (OutKind::State, cfg.topics.state_topic.as_str()),
        (OutKind::Observation, cfg.topics.observation_topic.as_str()),
        (OutKind::Action, cfg.topics.action_topic.as_str()),
    ];
    for (kind, topic) in fixed {
        if kind != OutKind::Forward || cfg.topics.publish_forward_commands {
            out.push(OutPort {
                kind,
                topic: topic.to_owned(),
            });
        }
    }
    Ok(out)
}

/// A message to send.
#[derive(Debug, Clone, PartialEq)]
pub enum Outgoing {
    JointState(JointState),
    Trajectory(JointTrajectory),
    Float64Array(Float64MultiArray),
    Float32Array(Float32MultiArray),
    String(msgs::std_msgs::String),
}

/// Which subscriptions a drain takes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Drain {
    /// Every one (robust to a lost readiness event).
    All,
    /// Those the transport reported readable since they were last emptied.
    Pending,
}

/// A message taken from input port `port` (its index in [`inputs`]): decoded, or why not.
pub type Received = std::result::Result<Incoming, String>;

/// What moves the messages: DDS (`dds.rs`) today.
pub trait Transport {
    /// Wait up to `timeout` for messages (a signal only ends the wait early).
    fn wait(&mut self, timeout: Duration) -> Result<()>;
    /// Take what has arrived, port by port in [`inputs`]' order, each message to `feed`.
    fn drain(&mut self, how: Drain, feed: &mut dyn FnMut(usize, Received));
    /// Send `msg` on output port `port` (its index in [`outputs`]); false if it failed.
    fn send(&mut self, port: usize, msg: Outgoing) -> bool;
    /// Messages the transport dropped because the loop fell behind (ROS 1's lagged
    /// subscribers); DDS's bounded histories drop by QoS and count nothing here.
    fn dropped(&self) -> u64 {
        0
    }
}

/// ROS time on the wall clock, as publishers stamp headers.
pub fn wall_time() -> Time {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    Time::from_nanos(i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// Output port indexes by role (every port but the forward commands is always there).
#[derive(Debug, Clone, Default)]
struct Outs {
    joint_commands: usize,
    trajectories: Vec<usize>,
    forward: Option<usize>,
    state: usize,
    observation: usize,
    action: usize,
}

/// What arriving messages do to the controller, and what a tick sends: the transport-neutral
/// half of the node's I/O.
pub struct Router {
    inputs: Vec<InPort>,
    /// Per input port: whether its next undecodable message is warned about (once per port
    /// until a message decodes again; all are counted).
    warn_undecodable: Vec<bool>,
    outs: Outs,
    controllers: ControllerMap,
    /// Trajectories stamped zero ("start now", real time) or with the sensor stamp (lockstep).
    trajectory_stamp_zero: bool,
    /// Joint names of `/joint_commands`, in policy order.
    names: Vec<String>,
    refusals: RefusalLog,
    /// The e-stop's changes in the log, bounded.
    estop_log: EstopLog,
}

impl Router {
    /// The router of `cfg`'s ports (`inputs`, `outputs`); `controllers` get a trajectory each.
    pub fn new(
        cfg: &NodeConfig,
        inputs: Vec<InPort>,
        outputs: &[OutPort],
        joint_names: Vec<String>,
        controllers: ControllerMap,
    ) -> Router {
        let mut outs = Outs::default();
        for (i, p) in outputs.iter().enumerate() {
            match p.kind {
                OutKind::JointCommands => outs.joint_commands = i,
                OutKind::Trajectory(_) => outs.trajectories.push(i),
                OutKind::Forward => outs.forward = Some(i),
                OutKind::State => outs.state = i,
                OutKind::Observation => outs.observation = i,
                OutKind::Action => outs.action = i,
            }
        }
        Router {
            warn_undecodable: vec![true; inputs.len()],
            inputs,
            outs,
            controllers,
            trajectory_stamp_zero: cfg.mode == LoopMode::Realtime,
            names: joint_names,
            refusals: RefusalLog::default(),
            estop_log: EstopLog::default(),
        }
    }

    /// Feed everything that has arrived into the controller, in [`inputs`]' order: `/clock`
    /// first (it times the rest), operator requests, the emergency stop, then velocity
    /// commands, sensors, base height. Operator requests come before the e-stop: samples of two
    /// topics taken in one drain have lost their order, and a request judged before an e-stop
    /// change that may have come first is judged conservatively (a `reset` or `walk` sent
    /// after a release is refused as if still engaged; one sent before an engage is forgotten
    /// by it). Commands come before sensors because in lockstep the sensors' stamps move the
    /// clock: a Twist sent after tick k's answer is timed at tick k whether the node wakes for
    /// it alone or only together with tick k+1's sensors (how busy the host is must not
    /// decide when a command goes stale).
    pub fn drain(&mut self, transport: &mut dyn Transport, inbox: &mut Inbox<'_>, how: Drain) {
        if let Some(line) = self.estop_log.flush(Instant::now()) {
            warn!("{line}");
        }
        transport.drain(how, &mut |port, msg| self.feed(inbox, port, msg));
    }

    fn feed(&mut self, i: &mut Inbox<'_>, port: usize, msg: Received) {
        let m = match msg {
            Ok(m) => {
                if let Some(w) = self.warn_undecodable.get_mut(port) {
                    *w = true;
                }
                m
            }
            Err(detail) => return self.undecodable(i, port, &detail),
        };
        match m {
            Incoming::Clock(m) => i.clock(m.clock, Instant::now()),
            Incoming::Operator(m) => operator(i, &m.data),
            Incoming::Estop(m) => {
                if i.estop(m.data, Instant::now()) {
                    if let Some(line) = self.estop_log.change(m.data, Instant::now()) {
                        warn!("{line}");
                    }
                }
            }
            Incoming::Cmd(m) => {
                let outcome = i.command(&m, Instant::now());
                log_refusal(&mut self.refusals, &outcome);
            }
            Incoming::CmdStamped(m) => {
                let wall_s = wall_time().as_secs_f64();
                let outcome = i.command_stamped(&m, Instant::now(), wall_s);
                log_refusal(&mut self.refusals, &outcome);
            }
            Incoming::JointStates(m) => {
                if let Err(err) = i.joint_state(&m, Instant::now()) {
                    debug!("rejected JointState: {err}");
                }
            }
            Incoming::Imu(m) => {
                if let Err(err) = i.imu(&m, Instant::now()) {
                    debug!("rejected Imu: {err}");
                }
            }
            Incoming::BaseHeight(m) => i.base_height(m.pose.pose.position.z, Instant::now()),
        }
    }

    fn undecodable(&mut self, inbox: &mut Inbox<'_>, port: usize, detail: &str) {
        inbox.undecodable();
        let detail = payload::cut(detail, 4 * payload::PREFIX_BYTES);
        let topic = self.inputs.get(port).map_or("?", |p| p.topic.as_str());
        let warn_now = self
            .warn_undecodable
            .get_mut(port)
            .is_some_and(|w| std::mem::replace(w, false));
        if warn_now {
            warn!(
                "undecodable message on {topic}: {detail} (more like it are counted in /policy/state, not logged)"
            );
        } else {
            debug!("undecodable message on {topic}: {detail}");
        }
    }

    /// A tick's output: `/joint_commands` stamped `stamp`, the forward commands, and the
    /// observation and action when the policy ran.
    pub fn publish_tick(
        &self,
        t: &mut dyn Transport,
        ctl: &Controller,
        r: &TickReport,
        stamp: Time,
        stats: &mut LoopStats,
    ) {
        self.publish_joint_commands(t, ctl, stamp, stats);
        if let (Some(fw), Some(targets)) = (self.outs.forward, ctl.targets()) {
            let m = Float64MultiArray {
                layout: MultiArrayLayout::vector("joints", targets.len()),
                data: targets.to_vec(),
            };
            if !t.send(fw, Outgoing::Float64Array(m)) {
                stats.publish_errors += 1;
            }
        }
        if r.policy_ran {
            let obs = Float32MultiArray {
                layout: MultiArrayLayout::vector("observation", ctl.observation().len()),
                data: ctl.observation().to_vec(),
            };
            let act = Float32MultiArray {
                layout: MultiArrayLayout::vector("action", ctl.action().len()),
                data: ctl.action().to_vec(),
            };
            let (o, a) = (self.outs.observation, self.outs.action);
            if !t.send(o, Outgoing::Float32Array(obs)) || !t.send(a, Outgoing::Float32Array(act)) {
                stats.publish_errors += 1;
            }
        }
    }

    /// The controller's current targets on `/joint_commands`, stamped with the sensor stamp
    /// they answer. False when there are no targets yet.
    pub fn publish_joint_commands(
        &self,
        t: &mut dyn Transport,
        ctl: &Controller,
        stamp: Time,
        stats: &mut LoopStats,
    ) -> bool {
        let Some(targets) = ctl.targets() else {
            return false;
        };
        let js = JointState {
            header: Header {
                stamp,
                frame_id: String::new(),
            },
            name: self.names.clone(),
            position: targets.to_vec(),
            velocity: vec![],
            effort: vec![],
        };
        if !t.send(self.outs.joint_commands, Outgoing::JointState(js)) {
            stats.publish_errors += 1;
        }
        if !self.outs.trajectories.is_empty() {
            let t_stamp = if self.trajectory_stamp_zero {
                Time::ZERO
            } else {
                stamp
            };
            // `targets()` are finite by the controller's guard; the builder checks again.
            match self.controllers.build(targets, t_stamp) {
                Ok(msgs) => {
                    for (p, m) in self.outs.trajectories.iter().zip(msgs) {
                        if !t.send(*p, Outgoing::Trajectory(m)) {
                            stats.publish_errors += 1;
                        }
                    }
                }
                Err(e) => error!("no trajectory sent: {e}"),
            }
        }
        true
    }

    /// `/policy/state`: the controller's status at `now`, the loop's counters and the
    /// real-time settings in force.
    pub fn publish_state(
        &self,
        t: &mut dyn Transport,
        ctl: &Controller,
        now: f64,
        stats: &LoopStats,
        realtime: &InForce,
    ) {
        let msg = StateMsg {
            status: ctl.status(now),
            loop_stats: stats,
            realtime,
        };
        match serde_json::to_string(&msg) {
            Ok(data) => {
                let _ = t.send(
                    self.outs.state,
                    Outgoing::String(msgs::std_msgs::String { data }),
                );
            }
            Err(e) => error!("state JSON: {e}"),
        }
    }
}

/// An operator request (`walk`, `stop`, `reset`, `excite`), judged and logged.
fn operator(i: &mut Inbox<'_>, data: &str) {
    if excitation::is_request(data) {
        // judged on the next tick (excitation.rs); a refusal is logged then
        info!("operator request: excite");
        i.ctl.on_excite();
        return;
    }
    match data.parse::<Operator>() {
        Ok(op) => match i.operator(op) {
            Request::Accepted => info!("operator request: {op:?}"),
            Request::NoEffect => {
                info!(
                    "operator request: {op:?} (nothing to do in {})",
                    i.ctl.pending_mode()
                )
            }
            Request::Refused(why) => warn!("operator request: {op:?} refused: {why}"),
        },
        Err(err) => warn!("{err} (or excite)"),
    }
}

#[derive(Serialize)]
struct StateMsg<'a> {
    #[serde(flatten)]
    status: Status<'a>,
    #[serde(rename = "loop")]
    loop_stats: &'a LoopStats,
    realtime: &'a InForce,
}

fn log_refusal(refusals: &mut RefusalLog, outcome: &Result<(), CommandError>) {
    let first = refusals.should_log(outcome); // also forgets the kinds once one is accepted
    if let Err(err) = outcome {
        if first {
            warn!("{err} (more like it are counted in /policy/state, not logged)");
        } else {
            debug!("{err}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inputs_follow_the_configuration_in_drain_order() {
        let mut cfg = NodeConfig::default();
        let kinds = |cfg: &NodeConfig| inputs(cfg).iter().map(|p| p.kind).collect::<Vec<_>>();
        let all = kinds(&cfg);
        let mut sorted = all.clone();
        sorted.sort();
        assert_eq!(all, sorted, "drain order is InKind's order");
        assert!(
            !all.contains(&InKind::Clock),
            "no /clock without use_sim_time"
        );
        cfg.use_sim_time = true;
        cfg.estop.estop_topic = String::new();
        cfg.topics.base_height_topic = "/odom".into();
        let k = kinds(&cfg);
        assert_eq!(
            k.first(),
            Some(&InKind::Clock),
            "/clock first: it times the rest"
        );
        assert!(
            !k.contains(&InKind::Estop),
            "an empty topic is no subscription"
        );
        assert_eq!(k.last(), Some(&InKind::BaseHeight));
        assert!(k.contains(&InKind::JointStates) && k.contains(&InKind::Imu));
    }

    #[test]
    fn outputs_name_each_publisher_once() {
        let mut cfg = NodeConfig::default();
        cfg.topics.publish_forward_commands = true;
        let map = ControllerMap::new(&[], &[], 0.02).unwrap();
        let outs = outputs(&cfg, &map).unwrap();
        let kinds: Vec<OutKind> = outs.iter().map(|p| p.kind).collect();
        assert_eq!(
            kinds,
            [
                OutKind::JointCommands,
                OutKind::Forward,
                OutKind::State,
                OutKind::Observation,
                OutKind::Action
            ]
        );
        cfg.topics.publish_forward_commands = false;
        let outs = outputs(&cfg, &map).unwrap();
        assert!(!outs.iter().any(|p| p.kind == OutKind::Forward));
    }

    #[test]
    fn wall_time_is_ros_time_now() {
        let a = wall_time().as_secs_f64();
        let b = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .unwrap()
            .as_secs_f64();
        assert!((b - a).abs() < 1.0 && a > 1.6e9, "{a} {b}");
    }
}
