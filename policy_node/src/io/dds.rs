//! The DDS transport (ROS 2): the participant (loopback only unless asked), the ROS node with
//! its read-only parameters and `/rosout`, and a subscription or publisher per port of
//! [`ports`](crate::io::ports) with its QoS. It moves messages only.

use crate::io::logger::Logger;
use crate::io::ports::{Delivery, Drain, InKind, InPort, Incoming, OutKind, OutPort, Outgoing};
use crate::io::ports::{Received, Transport};
use crate::runtime::config::{DiscoveryRange, NodeConfig};
use anyhow::{anyhow, Context as _, Result};
use log::{error, info, warn};
use msgs::geometry_msgs::{Twist, TwistStamped};
use msgs::nav_msgs::Odometry;
use msgs::rosgraph_msgs::Clock;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::{Bool, Float32MultiArray, Float64MultiArray};
use msgs::trajectory_msgs::JointTrajectory;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::{DomainParticipantBuilder, Topic};
use ros2_client::qos::{History, WhenFull};
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue};
use ros2_client::{Publisher, QosProfile, Subscription};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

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

fn qos(d: Delivery) -> QosProfile {
    match d {
        Delivery::Sensor => SENSOR_QOS,
        Delivery::Reliable => RELIABLE_IN_QOS,
        Delivery::Estop => ESTOP_IN_QOS,
        Delivery::Command => COMMAND_OUT_QOS,
        Delivery::Debug => DEBUG_OUT_QOS,
    }
}

/// Most samples taken from one subscription per drain (bounds the work per wake-up).
const MAX_DRAIN: usize = 1000;

/// A set of the node's subscriptions, by their poll tokens (a port's index): the ones with
/// news to take. `mio` reports a subscription readable when a sample has arrived since its last
/// `take()` (RustDDS writes a notification after the sample is in the reader's cache, and
/// `take()` reads the notifications first), so a drain may skip every subscription not in the
/// set.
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

/// One subscription of each message type a port may carry.
enum Sub {
    Clock(Subscription<Clock>),
    Str(Subscription<msgs::std_msgs::String>),
    Bool(Subscription<Bool>),
    Twist(Subscription<Twist>),
    TwistStamped(Subscription<TwistStamped>),
    JointState(Subscription<JointState>),
    Imu(Subscription<Imu>),
    Odometry(Subscription<Odometry>),
}

/// One publisher of each message type a port may send.
enum Pub {
    JointState(Publisher<JointState>),
    Trajectory(Publisher<JointTrajectory>),
    Float64Array(Publisher<Float64MultiArray>),
    Float32Array(Publisher<Float32MultiArray>),
    Str(Publisher<msgs::std_msgs::String>),
}

/// The node on DDS.
pub struct Dds {
    node: Node,
    subs: Vec<Sub>,
    pubs: Vec<Pub>,
    poll: Poll,
    events: Events,
    /// Subscriptions the poll reported readable and no drain has emptied since.
    pending: Pending,
}

impl Dds {
    /// The participant and the ROS node of `cfg`, a subscription per `inputs` and a publisher
    /// per `outputs` (in their orders: a port's index is its poll token).
    pub fn start(
        cfg: &NodeConfig,
        range: DiscoveryRange,
        domain: u16,
        logger: &'static Logger,
        inputs: &[InPort],
        outputs: &[OutPort],
    ) -> Result<Dds> {
        let mut node = start_node(cfg, range, domain, logger)?;
        let mut subs = Vec::new();
        for p in inputs {
            subs.push(subscribe(&mut node, cfg, p)?);
        }
        let mut pubs = Vec::new();
        for p in outputs {
            pubs.push(advertise(&mut node, cfg, p)?);
        }
        let poll = Poll::new()?;
        for (i, s) in subs.iter_mut().enumerate() {
            let (r, t) = (poll.registry(), Token(i));
            match s {
                Sub::Clock(s) => r.register(s, t, Interest::READABLE),
                Sub::Str(s) => r.register(s, t, Interest::READABLE),
                Sub::Bool(s) => r.register(s, t, Interest::READABLE),
                Sub::Twist(s) => r.register(s, t, Interest::READABLE),
                Sub::TwistStamped(s) => r.register(s, t, Interest::READABLE),
                Sub::JointState(s) => r.register(s, t, Interest::READABLE),
                Sub::Imu(s) => r.register(s, t, Interest::READABLE),
                Sub::Odometry(s) => r.register(s, t, Interest::READABLE),
            }?;
        }
        Ok(Dds {
            node,
            subs,
            pubs,
            poll,
            events: Events::with_capacity(64),
            pending: Pending::default(),
        })
    }

    /// The ROS node (its graph, parameters and `/rosout`).
    pub fn node(&self) -> &Node {
        &self.node
    }
}

impl Transport for Dds {
    fn wait(&mut self, timeout: Duration) -> Result<()> {
        match self.poll.poll(&mut self.events, Some(timeout)) {
            Err(e) if e.kind() != std::io::ErrorKind::Interrupted => return Err(e.into()),
            _ => {}
        }
        for e in self.events.iter() {
            self.pending.mark(e.token());
        }
        Ok(())
    }

    /// Only the pending subscriptions are taken from (every one for [`Drain::All`]); each
    /// leaves the set unless the bound on one drain left samples behind.
    fn drain(&mut self, how: Drain, feed: &mut dyn FnMut(usize, Received)) {
        if how == Drain::All {
            self.pending = Pending::ALL;
        }
        for (i, s) in self.subs.iter_mut().enumerate() {
            let token = Token(i);
            if !self.pending.take(token) {
                continue;
            }
            let f = &mut |m| feed(i, m);
            let all_taken = match s {
                Sub::Clock(s) => take(s, Incoming::Clock, f),
                Sub::Str(s) => take(s, Incoming::Operator, f),
                Sub::Bool(s) => take(s, Incoming::Estop, f),
                Sub::Twist(s) => take(s, Incoming::Cmd, f),
                Sub::TwistStamped(s) => take(s, Incoming::CmdStamped, f),
                Sub::JointState(s) => take(s, Incoming::JointStates, f),
                Sub::Imu(s) => take(s, Incoming::Imu, f),
                Sub::Odometry(s) => take(s, |m| Incoming::BaseHeight(Box::new(m)), f),
            };
            if !all_taken {
                self.pending.mark(token);
            }
        }
    }

    fn send(&mut self, port: usize, msg: Outgoing) -> bool {
        let sent = match (self.pubs.get(port), msg) {
            (Some(Pub::JointState(p)), Outgoing::JointState(m)) => p.publish(m).is_ok(),
            (Some(Pub::Trajectory(p)), Outgoing::Trajectory(m)) => p.publish(m).is_ok(),
            (Some(Pub::Float64Array(p)), Outgoing::Float64Array(m)) => p.publish(m).is_ok(),
            (Some(Pub::Float32Array(p)), Outgoing::Float32Array(m)) => p.publish(m).is_ok(),
            (Some(Pub::Str(p)), Outgoing::String(m)) => p.publish(m).is_ok(),
            _ => {
                error!("no publisher of that type on output port {port}");
                false
            }
        };
        sent
    }
}

/// Take all that has arrived on `sub` (the poll is edge-triggered), up to [`MAX_DRAIN`]; false
/// when the bound left samples behind.
fn take<M: 'static + DeserializeOwned>(
    sub: &mut Subscription<M>,
    wrap: fn(M) -> Incoming,
    feed: &mut dyn FnMut(Received),
) -> bool {
    for _ in 0..MAX_DRAIN {
        match sub.take() {
            Ok(Some((m, _))) => feed(Ok(wrap(m))),
            Ok(None) => return true,
            Err(e) => feed(Err(e.to_string())),
        }
    }
    false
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

fn subscribe(node: &mut Node, cfg: &NodeConfig, p: &InPort) -> Result<Sub> {
    fn sub<M: 'static + DeserializeOwned>(
        node: &mut Node,
        cfg: &NodeConfig,
        p: &InPort,
    ) -> Result<Subscription<M>> {
        let q = qos(p.kind.delivery());
        let t = dds_topic(node, cfg, &p.topic, p.kind.ty(), &q)?;
        node.create_subscription(&t, Some(q))
            .map_err(|e| anyhow!("subscribing to {}: {e:?}", p.topic))
    }
    Ok(match p.kind {
        InKind::Clock => Sub::Clock(sub(node, cfg, p)?),
        InKind::Operator => Sub::Str(sub(node, cfg, p)?),
        InKind::Estop => Sub::Bool(sub(node, cfg, p)?),
        InKind::Cmd => Sub::Twist(sub(node, cfg, p)?),
        InKind::CmdStamped => Sub::TwistStamped(sub(node, cfg, p)?),
        InKind::JointStates => Sub::JointState(sub(node, cfg, p)?),
        InKind::Imu => Sub::Imu(sub(node, cfg, p)?),
        InKind::BaseHeight => Sub::Odometry(sub(node, cfg, p)?),
    })
}

fn advertise(node: &mut Node, cfg: &NodeConfig, p: &OutPort) -> Result<Pub> {
    fn publisher<M: Serialize>(
        node: &mut Node,
        cfg: &NodeConfig,
        p: &OutPort,
    ) -> Result<Publisher<M>> {
        let q = qos(p.kind.delivery());
        let t = dds_topic(node, cfg, &p.topic, p.kind.ty(), &q)?;
        node.create_publisher(&t, Some(q))
            .map_err(|e| anyhow!("publishing {}: {e:?}", p.topic))
    }
    Ok(match p.kind {
        OutKind::JointCommands => Pub::JointState(publisher(node, cfg, p)?),
        OutKind::Trajectory(_) => Pub::Trajectory(publisher(node, cfg, p)?),
        OutKind::Forward => Pub::Float64Array(publisher(node, cfg, p)?),
        OutKind::State => Pub::Str(publisher(node, cfg, p)?),
        OutKind::Observation | OutKind::Action => Pub::Float32Array(publisher(node, cfg, p)?),
    })
}

/// The DDS participant, the ROS node with its (read-only) parameters and `/rosout`, and the
/// spinner thread that serves parameter services and the graph.
fn start_node(
    cfg: &NodeConfig,
    range: DiscoveryRange,
    domain: u16,
    logger: &'static Logger,
) -> Result<Node> {
    let mut builder = DomainParticipantBuilder::new(domain);
    match range {
        DiscoveryRange::Localhost => {
            builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
            info!("DDS domain {domain}, loopback only (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)");
        }
        DiscoveryRange::Subnet => {
            warn!("DDS domain {domain} on ALL network interfaces (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET)")
        }
    }
    let dp = builder.build().context("creating the DDS participant")?;
    let ctx = Context::from_domain_participant(dp).context("creating the ROS context")?;

    let mut opts = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true);
    for (name, v) in cfg.entries() {
        if name != "use_sim_time" {
            opts = opts.declare_parameter(&name, ros_value(&v));
        }
    }
    // Declaring runs the validator too: only refuse changes once the node is up.
    let declared = Arc::new(AtomicBool::new(false));
    let declared_v = declared.clone();
    let opts = opts.parameter_validator(Box::new(move |name, _v| {
        if name == "use_sim_time" || !declared_v.load(Ordering::Relaxed) {
            Ok(())
        } else {
            Err(format!(
                "parameter {name} is read-only at run time; restart the node to change it"
            ))
        }
    }));
    let mut node = ctx
        .new_node(
            NodeName::new(&cfg.namespace, &cfg.node_name)
                .map_err(|e| anyhow!("node name: {e:?}"))?,
            opts,
        )
        .map_err(|e| anyhow!("creating node: {e:?}"))?;
    declared.store(true, Ordering::Relaxed);
    logger.attach(&node);
    if cfg.use_sim_time {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true))
            .map_err(|e| anyhow!(e))?;
    }
    let spinner = node.spinner().map_err(|e| anyhow!("spinner: {e:?}"))?;
    std::thread::Builder::new()
        .name("ros-spinner".into())
        .spawn(move || {
            if let Err(e) = futures::executor::block_on(spinner.spin()) {
                error!("ROS spinner stopped: {e:?}");
            }
        })
        .context("spawning the spinner")?;
    Ok(node)
}

fn ros_value(v: &serde_yaml::Value) -> ParameterValue {
    use serde_yaml::Value as Y;
    match v {
        Y::Bool(b) => ParameterValue::Boolean(*b),
        Y::Number(n) if n.is_i64() => ParameterValue::Integer(n.as_i64().unwrap_or_default()),
        Y::Number(n) => ParameterValue::Double(n.as_f64().unwrap_or(f64::NAN)),
        Y::String(s) => ParameterValue::String(s.clone()),
        Y::Sequence(s) if s.iter().all(|x| x.is_f64() || x.is_i64()) && !s.is_empty() => {
            ParameterValue::DoubleArray(s.iter().filter_map(|x| x.as_f64()).collect())
        }
        Y::Sequence(s) => ParameterValue::StringArray(
            s.iter()
                .filter_map(|x| x.as_str().map(String::from))
                .collect(),
        ),
        _ => ParameterValue::NotSet,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pending_subscriptions_leave_the_set_when_taken() {
        let mut p = Pending::default();
        assert!(!p.take(Token(1)));
        p.mark(Token(1));
        p.mark(Token(6));
        assert!(p.take(Token(1)));
        assert!(!p.take(Token(1)), "taken once");
        assert!(p.take(Token(6)));
        assert_eq!(p, Pending::default());
        // a token no subscription has is ignored, not a panic
        p.mark(Token(40));
        assert!(!p.take(Token(40)));
        assert_eq!(p, Pending::default());
        p.mark(Token(0));
        assert!(!p.take(Token(1 << 32)), "not port 0's bit by truncation");
        assert!(p.take(Token(0)));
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
    fn parameters_become_ros_values() {
        use serde_yaml::Value as Y;
        assert_eq!(ros_value(&Y::Bool(true)), ParameterValue::Boolean(true));
        assert_eq!(
            ros_value(&serde_yaml::from_str("2").unwrap()),
            ParameterValue::Integer(2)
        );
        assert_eq!(
            ros_value(&serde_yaml::from_str("0.5").unwrap()),
            ParameterValue::Double(0.5)
        );
        assert_eq!(
            ros_value(&serde_yaml::from_str("[1.0, 2]").unwrap()),
            ParameterValue::DoubleArray(vec![1.0, 2.0])
        );
        assert_eq!(
            ros_value(&serde_yaml::from_str("[a, b]").unwrap()),
            ParameterValue::StringArray(vec!["a".into(), "b".into()])
        );
        assert_eq!(
            ros_value(&Y::Sequence(vec![])),
            ParameterValue::StringArray(vec![])
        );
        // every node parameter has a representable value
        for (k, v) in NodeConfig::default().entries() {
            assert_ne!(ros_value(&v), ParameterValue::NotSet, "{k}");
        }
    }
}
