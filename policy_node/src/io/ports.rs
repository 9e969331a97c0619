//! The node's DDS side: its topics with their QoS, the subscriptions drained into the
//! controller (through [`Inbox`]) and the publishers of its output. It moves messages only;
//! what they mean is decided in the library.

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
use anyhow::{anyhow, Result};
use log::{debug, error, info, warn};
use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::{Twist, TwistStamped};
use msgs::nav_msgs::Odometry;
use msgs::rosgraph_msgs::Clock;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::{Bool, Float32MultiArray, Float64MultiArray, Header, MultiArrayLayout};
use msgs::trajectory_msgs::JointTrajectory;
use ros2_client::dds::rustdds::mio1::{Interest, Registry, Token};
use ros2_client::dds::rustdds::Topic;
use ros2_client::qos::{History, WhenFull};
use ros2_client::{MessageTypeName, Name, Node, Publisher, QosProfile, ReadError, Subscription};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const SENSOR_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .history(History::KeepLast { depth: 10 });
const RELIABLE_IN_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 10 });
// The e-stop keeps every sample until the loop reads it: with KEEP_LAST 10, a flood of more
// than 10 changes between two reads could drop an engaged sample before the node saw it (an
// edge lost). 1000 Bools are a few kilobytes; the loop reads on every message.
const ESTOP_IN_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 1000 });
const COMMAND_OUT_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 1 });
const DEBUG_OUT_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 10 });

/// ROS message type names, `(package, type)`.
mod ty {
    type Name = (&'static str, &'static str);
    pub const JOINT_STATE: Name = ("sensor_msgs", "JointState");
    pub const IMU: Name = ("sensor_msgs", "Imu");
    pub const TWIST: Name = ("geometry_msgs", "Twist");
    pub const TWIST_STAMPED: Name = ("geometry_msgs", "TwistStamped");
    pub const STRING: Name = ("std_msgs", "String");
    pub const ODOMETRY: Name = ("nav_msgs", "Odometry");
    pub const CLOCK: Name = ("rosgraph_msgs", "Clock");
    pub const BOOL: Name = ("std_msgs", "Bool");
    pub const JOINT_TRAJECTORY: Name = ("trajectory_msgs", "JointTrajectory");
    pub const FLOAT64_ARRAY: Name = ("std_msgs", "Float64MultiArray");
    pub const FLOAT32_ARRAY: Name = ("std_msgs", "Float32MultiArray");
}

/// Most samples taken from one subscription per drain (bounds the work per wake-up).
const MAX_DRAIN: usize = 1000;

/// A set of the node's subscriptions, by their poll tokens: the ones with news to take.
/// `mio` reports a subscription readable when a sample has arrived since its last `take()`
/// (RustDDS writes a notification after the sample is in the reader's cache, and `take()`
/// reads the notifications first), so a drain may skip every subscription not in the set.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Pending(u32);

impl Pending {
    /// Every subscription: a full drain.
    pub const ALL: Pending = Pending(u32::MAX);

    /// `token`'s bit; none for a token beyond the set (no subscription has one).
    fn bit(token: Token) -> u32 {
        u32::try_from(token.0)
            .ok()
            .and_then(|t| 1u32.checked_shl(t))
            .unwrap_or(0)
    }

    pub fn mark(&mut self, token: Token) {
        self.0 |= Self::bit(token);
    }

    /// Whether `token` was in the set; it is not any more.
    fn take(&mut self, token: Token) -> bool {
        let bit = Self::bit(token);
        let had = self.0 & bit != 0;
        self.0 &= !bit;
        had
    }
}

/// The poll token of each subscription (also its bit in [`Pending`]).
mod token {
    use super::Token;
    pub const JOINT_STATES: Token = Token(0);
    pub const IMU: Token = Token(1);
    pub const CMD_VEL: Token = Token(2);
    pub const CMD_VEL_STAMPED: Token = Token(3);
    pub const OPERATOR: Token = Token(4);
    pub const BASE_HEIGHT: Token = Token(5);
    pub const CLOCK: Token = Token(6);
    pub const ESTOP: Token = Token(7);
}

/// Split an absolute topic name into a ros2-client `Name`; relative names go under `namespace`.
pub fn topic_name(topic: &str, namespace: &str) -> Result<Name> {
    let full = if topic.starts_with('/') {
        topic.to_owned()
    } else {
        format!("{}/{}", namespace.trim_end_matches('/'), topic)
    };
    let (ns, base) = full
        .rsplit_once('/')
        .ok_or_else(|| anyhow!("bad topic name {topic:?}"))?;
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| anyhow!("bad topic name {topic:?}: {e:?}"))
}

/// ROS time on the wall clock, as publishers stamp headers.
pub fn wall_time() -> Time {
    let d = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap_or_default();
    Time::from_nanos(i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

/// One subscription, with its topic for the log and whether its next undecodable message is
/// warned about (once per subscription until a message decodes again; all are counted).
struct In<M> {
    sub: Subscription<M>,
    topic: String,
    token: Token,
    warn_undecodable: bool,
}

impl<M: 'static + DeserializeOwned> In<M> {
    fn new(
        node: &mut Node,
        cfg: &NodeConfig,
        topic: &str,
        ty: (&str, &str),
        qos: QosProfile,
        token: Token,
    ) -> Result<In<M>> {
        let t = dds_topic(node, cfg, topic, ty, &qos)?;
        let sub = node
            .create_subscription(&t, Some(qos))
            .map_err(|e| anyhow!("subscribing to {topic}: {e:?}"))?;
        Ok(In {
            sub,
            topic: topic.to_owned(),
            token,
            warn_undecodable: true,
        })
    }

    /// If this subscription is `pending`, take all that has arrived (the poll is
    /// edge-triggered), feeding each message with `feed`; it stays pending if the bound on one
    /// drain left samples behind.
    fn drain(
        &mut self,
        inbox: &mut Inbox<'_>,
        pending: &mut Pending,
        mut feed: impl FnMut(&mut Inbox<'_>, M),
    ) {
        if !pending.take(self.token) {
            return;
        }
        for _ in 0..MAX_DRAIN {
            match self.sub.take() {
                Ok(Some((m, _))) => {
                    self.warn_undecodable = true;
                    feed(inbox, m);
                }
                Ok(None) => return,
                Err(e) => self.undecodable(inbox, &e),
            }
        }
        pending.mark(self.token);
    }

    fn undecodable(&mut self, inbox: &mut Inbox<'_>, e: &ReadError) {
        inbox.undecodable();
        let detail = e.to_string();
        let detail = payload::cut(&detail, 4 * payload::PREFIX_BYTES);
        if std::mem::replace(&mut self.warn_undecodable, false) {
            warn!(
                "undecodable message on {}: {detail} (more like it are counted in /policy/state, not logged)",
                self.topic
            );
        } else {
            debug!("undecodable message on {}: {detail}", self.topic);
        }
    }

    fn register(&mut self, registry: &Registry) -> std::io::Result<()> {
        registry.register(&mut self.sub, self.token, Interest::READABLE)
    }
}

/// The DDS topic for a ROS topic name (in the node's namespace) and message type.
fn dds_topic(
    node: &mut Node,
    cfg: &NodeConfig,
    topic: &str,
    ty: (&str, &str),
    qos: &QosProfile,
) -> Result<Topic> {
    node.create_topic(
        &topic_name(topic, &cfg.namespace)?,
        MessageTypeName::new(ty.0, ty.1),
        qos,
    )
    .map_err(|e| anyhow!("topic {topic}: {e:?}"))
}

fn publisher<M: Serialize>(
    node: &mut Node,
    cfg: &NodeConfig,
    topic: &str,
    ty: (&str, &str),
    qos: QosProfile,
) -> Result<Publisher<M>> {
    let t = dds_topic(node, cfg, topic, ty, &qos)?;
    node.create_publisher(&t, Some(qos))
        .map_err(|e| anyhow!("publishing {topic}: {e:?}"))
}

/// An optional topic: empty name (or a switch off) means none.
fn optional<T>(on: bool, make: impl FnOnce() -> Result<T>) -> Result<Option<T>> {
    on.then(make).transpose()
}

/// Every subscription and publisher of the node.
pub struct Ports {
    joint_states: In<JointState>,
    imu: In<Imu>,
    cmd: In<Twist>,
    cmd_stamped: Option<In<TwistStamped>>,
    operator: In<msgs::std_msgs::String>,
    height: Option<In<Odometry>>,
    clock: Option<In<Clock>>,
    estop: Option<In<Bool>>,
    joint_commands: Publisher<JointState>,
    /// One per JointTrajectoryController, in the map's order.
    trajectories: Vec<Publisher<JointTrajectory>>,
    controllers: ControllerMap,
    /// Trajectories stamped zero ("start now", real time) or with the sensor stamp (lockstep).
    trajectory_stamp_zero: bool,
    forward: Option<Publisher<Float64MultiArray>>,
    state: Publisher<msgs::std_msgs::String>,
    observation: Publisher<Float32MultiArray>,
    action: Publisher<Float32MultiArray>,
    /// Joint names of `/joint_commands`, in policy order.
    names: Vec<String>,
    refusals: RefusalLog,
    /// The e-stop's changes in the log, bounded.
    estop_log: EstopLog,
}

impl Ports {
    /// Create the topics of `cfg` on `node`; `controllers` get a JointTrajectory publisher each.
    pub fn create(
        node: &mut Node,
        cfg: &NodeConfig,
        joint_names: Vec<String>,
        controllers: ControllerMap,
    ) -> Result<Ports> {
        let c = cfg;
        let mut trajectories = Vec::new();
        for topic in controllers.topics() {
            let topic = c.resolve_topic(&topic)?;
            info!("publishing trajectory_msgs/JointTrajectory on {topic}");
            trajectories.push(publisher(
                node,
                c,
                &topic,
                ty::JOINT_TRAJECTORY,
                COMMAND_OUT_QOS,
            )?);
        }
        Ok(Ports {
            joint_states: In::new(
                node,
                c,
                &c.joint_states_topic,
                ty::JOINT_STATE,
                SENSOR_QOS,
                token::JOINT_STATES,
            )?,
            imu: In::new(node, c, &c.imu_topic, ty::IMU, SENSOR_QOS, token::IMU)?,
            cmd: In::new(
                node,
                c,
                &c.cmd_vel_topic,
                ty::TWIST,
                SENSOR_QOS,
                token::CMD_VEL,
            )?,
            cmd_stamped: optional(!c.cmd_vel_stamped_topic.is_empty(), || {
                In::new(
                    node,
                    c,
                    &c.cmd_vel_stamped_topic,
                    ty::TWIST_STAMPED,
                    SENSOR_QOS,
                    token::CMD_VEL_STAMPED,
                )
            })?,
            operator: In::new(
                node,
                c,
                &c.operator_topic,
                ty::STRING,
                RELIABLE_IN_QOS,
                token::OPERATOR,
            )?,
            height: optional(!c.base_height_topic.is_empty(), || {
                In::new(
                    node,
                    c,
                    &c.base_height_topic,
                    ty::ODOMETRY,
                    SENSOR_QOS,
                    token::BASE_HEIGHT,
                )
            })?,
            // Our own /clock reader with the right type (ros2-client's built-in one declares
            // builtin_interfaces/Time, which a strict peer such as Cyclone does not match).
            clock: optional(c.use_sim_time, || {
                In::new(node, c, "/clock", ty::CLOCK, SENSOR_QOS, token::CLOCK)
            })?,
            // Reliable and deep: an emergency stop must not be a best-effort sample, nor one
            // dropped from a full history.
            estop: optional(!c.estop_topic.is_empty(), || {
                In::new(
                    node,
                    c,
                    &c.estop_topic,
                    ty::BOOL,
                    ESTOP_IN_QOS,
                    token::ESTOP,
                )
            })?,
            trajectories,
            controllers,
            trajectory_stamp_zero: c.mode == LoopMode::Realtime,
            joint_commands: publisher(
                node,
                c,
                &c.joint_commands_topic,
                ty::JOINT_STATE,
                COMMAND_OUT_QOS,
            )?,
            forward: optional(c.publish_forward_commands, || {
                publisher(
                    node,
                    c,
                    &c.forward_commands_topic,
                    ty::FLOAT64_ARRAY,
                    COMMAND_OUT_QOS,
                )
            })?,
            state: publisher(node, c, &c.state_topic, ty::STRING, DEBUG_OUT_QOS)?,
            observation: publisher(
                node,
                c,
                &c.observation_topic,
                ty::FLOAT32_ARRAY,
                DEBUG_OUT_QOS,
            )?,
            action: publisher(node, c, &c.action_topic, ty::FLOAT32_ARRAY, DEBUG_OUT_QOS)?,
            names: joint_names,
            refusals: RefusalLog::default(),
            estop_log: EstopLog::default(),
        })
    }

    /// Wake the poll on every subscription, each with its own token.
    pub fn register(&mut self, registry: &Registry) -> std::io::Result<()> {
        self.joint_states.register(registry)?;
        self.imu.register(registry)?;
        self.cmd.register(registry)?;
        if let Some(s) = self.cmd_stamped.as_mut() {
            s.register(registry)?;
        }
        self.operator.register(registry)?;
        if let Some(s) = self.height.as_mut() {
            s.register(registry)?;
        }
        if let Some(s) = self.clock.as_mut() {
            s.register(registry)?;
        }
        if let Some(s) = self.estop.as_mut() {
            s.register(registry)?;
        }
        Ok(())
    }

    /// Feed everything that has arrived into the controller: `/clock` first (it times the
    /// rest), operator requests, the emergency stop, then velocity commands, sensors, base
    /// height. Operator requests come before the e-stop: samples of two topics taken in one
    /// drain have lost their order, and a request judged before an e-stop change that may
    /// have come first is judged conservatively (a `reset` or `walk` sent after a release is
    /// refused as if still engaged; one sent before an engage is forgotten by it). Commands
    /// come before sensors because in lockstep the sensors' stamps move the clock: a Twist
    /// sent after tick k's answer is timed at tick k whether the node wakes for it alone or
    /// only together with tick k+1's sensors (how busy the host is must not decide when a
    /// command goes stale). Only the `pending` subscriptions are taken from; each leaves the
    /// set (unless the bound on one drain left samples behind).
    pub fn drain(&mut self, inbox: &mut Inbox<'_>, pending: &mut Pending) {
        if let Some(s) = self.clock.as_mut() {
            s.drain(inbox, pending, |i, m| i.clock(m.clock, Instant::now()));
        }
        self.operator.drain(inbox, pending, |i, m| {
            if excitation::is_request(&m.data) {
                // judged on the next tick (excitation.rs); a refusal is logged then
                info!("operator request: excite");
                i.ctl.on_excite();
                return;
            }
            match m.data.parse::<Operator>() {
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
        });
        let estop_log = &mut self.estop_log;
        if let Some(line) = estop_log.flush(Instant::now()) {
            warn!("{line}");
        }
        if let Some(s) = self.estop.as_mut() {
            s.drain(inbox, pending, |i, m| {
                if i.estop(m.data, Instant::now()) {
                    if let Some(line) = estop_log.change(m.data, Instant::now()) {
                        warn!("{line}");
                    }
                }
            });
        }
        let refusals = &mut self.refusals;
        self.cmd.drain(inbox, pending, |i, m| {
            log_refusal(refusals, &i.command(&m, Instant::now()));
        });
        if let Some(s) = self.cmd_stamped.as_mut() {
            s.drain(inbox, pending, |i, m| {
                let wall_s = wall_time().as_secs_f64();
                log_refusal(refusals, &i.command_stamped(&m, Instant::now(), wall_s));
            });
        }
        self.joint_states.drain(inbox, pending, |i, m| {
            if let Err(err) = i.joint_state(&m, Instant::now()) {
                debug!("rejected JointState: {err}");
            }
        });
        self.imu.drain(inbox, pending, |i, m| {
            if let Err(err) = i.imu(&m, Instant::now()) {
                debug!("rejected Imu: {err}");
            }
        });
        if let Some(s) = self.height.as_mut() {
            s.drain(inbox, pending, |i, m| {
                i.base_height(m.pose.pose.position.z, Instant::now())
            });
        }
    }

    /// A tick's output: `/joint_commands` stamped `stamp`, the forward commands, and the
    /// observation and action when the policy ran.
    pub fn publish_tick(
        &self,
        ctl: &Controller,
        r: &TickReport,
        stamp: Time,
        stats: &mut LoopStats,
    ) {
        self.publish_joint_commands(ctl, stamp, stats);
        if let (Some(fw), Some(targets)) = (&self.forward, ctl.targets()) {
            let m = Float64MultiArray {
                layout: MultiArrayLayout::vector("joints", targets.len()),
                data: targets.to_vec(),
            };
            if fw.publish(m).is_err() {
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
            if self.observation.publish(obs).is_err() || self.action.publish(act).is_err() {
                stats.publish_errors += 1;
            }
        }
    }

    /// The controller's current targets on `/joint_commands`, stamped with the sensor stamp
    /// they answer. False when there are no targets yet.
    pub fn publish_joint_commands(
        &self,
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
        if self.joint_commands.publish(js).is_err() {
            stats.publish_errors += 1;
        }
        if !self.trajectories.is_empty() {
            let t_stamp = if self.trajectory_stamp_zero {
                Time::ZERO
            } else {
                stamp
            };
            // `targets()` are finite by the controller's guard; the builder checks again.
            match self.controllers.build(targets, t_stamp) {
                Ok(msgs) => {
                    for (p, m) in self.trajectories.iter().zip(msgs) {
                        if p.publish(m).is_err() {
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
    pub fn publish_state(&self, ctl: &Controller, now: f64, stats: &LoopStats, realtime: &InForce) {
        let msg = StateMsg {
            status: ctl.status(now),
            loop_stats: stats,
            realtime,
        };
        match serde_json::to_string(&msg) {
            Ok(data) => {
                let _ = self.state.publish(msgs::std_msgs::String { data });
            }
            Err(e) => error!("state JSON: {e}"),
        }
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
    use ros2_client::NodeName;

    #[test]
    fn pending_subscriptions_leave_the_set_when_taken() {
        let mut p = Pending::default();
        assert!(!p.take(token::IMU));
        p.mark(token::IMU);
        p.mark(token::CLOCK);
        assert!(p.take(token::IMU));
        assert!(!p.take(token::IMU), "taken once");
        assert!(p.take(token::CLOCK));
        assert_eq!(p, Pending::default());
        // a token no subscription has is ignored, not a panic
        p.mark(Token(40));
        assert!(!p.take(Token(40)));
        assert_eq!(p, Pending::default());
        p.mark(token::JOINT_STATES);
        assert!(
            !p.take(Token(1 << 32)),
            "not joint_states' bit 0 by truncation"
        );
        assert!(p.take(token::JOINT_STATES));
        let mut all = Pending::ALL;
        for t in 0..8 {
            assert!(all.take(Token(t)), "{t}");
        }
    }

    #[test]
    fn topic_names_map_to_dds_names() {
        let node = NodeName::new("/", "policy_node").unwrap();
        let dds = |t: &str, ns: &str| topic_name(t, ns).unwrap().to_dds_name("rt", &node, "");
        assert_eq!(dds("/joint_states", "/"), "rt/joint_states");
        assert_eq!(dds("/imu/data", "/"), "rt/imu/data");
        assert_eq!(
            dds("/leg_position_controller/commands", "/"),
            "rt/leg_position_controller/commands"
        );
        assert_eq!(dds("cmd_vel", "/robot"), "rt/robot/cmd_vel");
        assert!(topic_name("/bad name", "/").is_err());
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
