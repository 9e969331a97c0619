//! The ROS 1 transport: the node joins a ROS 1 graph (a REEM-C's own rosmaster, at
//! `ROS_MASTER_URI`) over XML-RPC and TCPROS, with no ros1_bridge. The ports, what they mean
//! and the loops are the DDS node's ([`ports`](crate::io::ports), [`node`](crate::io::node));
//! only the moving of bytes differs. roslibrust (pure Rust, tokio) does the protocol; its
//! subscriptions run as tasks on a small runtime of their own and hand each message, decoded
//! into the node's message structs, to the loop through one channel, so the loop waits on that
//! channel as the DDS loop waits on its poll.
//!
//! * Types are checked by md5sum at connection time (a publisher of another type is refused
//!   by name in the log, by roslibrust); `msgs::ros1` holds the types to Debian's genpy.
//! * A subscriber that falls behind (`Lagged(n)`) loses the `n` oldest messages: they are
//!   counted (`ros1_lagged` in `/policy/state`'s loop counters), never a panic.
//! * Published headers are numbered (`seq`), as ROS 1 publishers do.
//! * The master is asked once, at start; if it dies later, established connections keep
//!   flowing (ROS 1's semantics) and the loop keeps its period.

use crate::io::ports::{Drain, InKind, InPort, Incoming, OutKind, OutPort, Outgoing};
use crate::io::ports::{Received, Transport};
use crate::runtime::config::{DiscoveryRange, NodeConfig};
use anyhow::{anyhow, Context as _, Result};
use log::{error, info, warn};
use msgs::ros1::types::{
    geometry_msgs as g1, nav_msgs as n1, rosgraph_msgs as r1, sensor_msgs as s1, std_msgs as sm1,
    trajectory_msgs as t1,
};
use msgs::ros1::{incoming, outgoing};
use roslibrust::ros1::{NodeHandle, Publisher, Subscriber};
use roslibrust::RosMessageType;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError, Sender};
use std::sync::Arc;
use std::time::Duration;

/// How long the master may take to answer at start-up before the node gives up.
const MASTER_TIMEOUT: Duration = Duration::from_secs(5);

/// Messages a subscription's TCPROS queue holds before the oldest are dropped (and counted).
fn queue_size(kind: InKind) -> usize {
    match kind {
        // every e-stop sample until the loop reads it (as the DDS QoS keeps 1000)
        InKind::Estop => 1000,
        InKind::Operator => 100,
        _ => 10,
    }
}

/// Where the node's master is: `ROS_MASTER_URI`, default the loopback master
/// (`http://127.0.0.1:11311`). `ROS_IP`/`ROS_HOSTNAME` are read as ROS 1 reads them (by
/// roslibrust). Like roscpp, the node's XML-RPC and TCPROS sockets listen on every interface.
pub fn master_uri() -> String {
    std::env::var("ROS_MASTER_URI")
        .ok()
        .filter(|s| !s.trim().is_empty())
        .unwrap_or_else(|| "http://127.0.0.1:11311".into())
}

/// One publisher of each ROS 1 type a port may send, with its header count.
enum Pub {
    JointState(Publisher<s1::JointState>, u32),
    Trajectory(Publisher<t1::JointTrajectory>, u32),
    Float64Array(Publisher<sm1::Float64MultiArray>),
    Float32Array(Publisher<sm1::Float32MultiArray>),
    Str(Publisher<sm1::String>),
}

/// The node on a ROS 1 graph.
pub struct Ros1 {
    runtime: tokio::runtime::Runtime,
    /// Kept: the last handle dropped shuts the node down.
    _node: NodeHandle,
    rx: Receiver<(usize, Received)>,
    /// Per input port, what arrived and no drain has taken yet.
    queued: Vec<VecDeque<Received>>,
    pubs: Vec<Pub>,
    lagged: Arc<AtomicU64>,
}

impl Ros1 {
    /// Register with the master as `cfg`'s node (its namespace and name), a subscriber per
    /// `inputs` and a publisher per `outputs`. A master that does not answer within a few
    /// seconds is an error naming `ROS_MASTER_URI`; so is one on another host unless
    /// `range` allows the network ([`check_network`]).
    pub fn start(
        cfg: &NodeConfig,
        range: DiscoveryRange,
        inputs: &[InPort],
        outputs: &[OutPort],
    ) -> Result<Ros1> {
        let master = master_uri();
        check_network(&master, range)?;
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("ros1")
            .enable_all()
            .build()
            .context("starting the ROS 1 runtime")?;
        let name = format!("{}/{}", cfg.namespace.trim_end_matches('/'), cfg.node_name);
        let node = runtime
            .block_on(async {
                tokio::time::timeout(MASTER_TIMEOUT, NodeHandle::new(&master, &name)).await
            })
            .map_err(|_| {
                anyhow!(
                    "ROS 1 master at ROS_MASTER_URI={master} did not answer within {} s (is roscore running, and ROS_MASTER_URI right?)",
                    MASTER_TIMEOUT.as_secs()
                )
            })?
            .map_err(|e| anyhow!("ROS 1 master at ROS_MASTER_URI={master}: {e}"))?;
        info!("ROS 1 node {name} registered with the master at {master}");
        let (tx, rx) = channel();
        let lagged = Arc::new(AtomicU64::new(0));
        for (i, p) in inputs.iter().enumerate() {
            let (tx, lagged) = (tx.clone(), lagged.clone());
            runtime.block_on(subscribe(&node, &runtime, i, p, tx, lagged))?;
        }
        let mut pubs = Vec::new();
        for p in outputs {
            pubs.push(runtime.block_on(advertise(&node, p))?);
        }
        Ok(Ros1 {
            runtime,
            _node: node,
            rx,
            queued: inputs.iter().map(|_| VecDeque::new()).collect(),
            pubs,
            lagged,
        })
    }

    fn queue(&mut self, (port, m): (usize, Received)) {
        if let Some(q) = self.queued.get_mut(port) {
            q.push_back(m);
        }
    }
}

/// ROS 1 stays on this host unless asked (DESIGN §7), by the switch the DDS side reads
/// (`ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`): on loopback the master must be on 127.0.0.1 and
/// the node advertises 127.0.0.1 (`ROS_IP`, set here when neither it nor `ROS_HOSTNAME` is).
fn check_network(master: &str, range: DiscoveryRange) -> Result<()> {
    let ip = std::env::var("ROS_IP").ok();
    let hostname = std::env::var("ROS_HOSTNAME").ok();
    if range == DiscoveryRange::Subnet {
        warn!("ROS 1 on the network (ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET): master {master}, ROS_IP {ip:?}, ROS_HOSTNAME {hostname:?}");
        return Ok(());
    }
    let local = |h: &Option<String>| h.as_deref().is_none_or(is_loopback_host);
    if !is_loopback(master) || !local(&ip) || !local(&hostname) {
        return Err(anyhow!(
            "ROS 1 is kept on this host: ROS_MASTER_URI={master}, ROS_IP={ip:?}, \
             ROS_HOSTNAME={hostname:?} leave it; to join a robot's graph set \
             ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (docs/DEPLOYING.md §1)"
        ));
    }
    if ip.is_none() && hostname.is_none() {
        // Sound: no other thread of this process exists yet (the ROS 1 runtime starts
        // next), so nothing reads the environment while it changes.
        std::env::set_var("ROS_IP", "127.0.0.1");
    }
    Ok(())
}

fn is_loopback_host(h: &str) -> bool {
    h == "localhost" || h.starts_with("127.")
}

fn is_loopback(uri: &str) -> bool {
    let host = uri
        .trim_start_matches("http://")
        .split([':', '/'])
        .next()
        .unwrap_or("");
    is_loopback_host(host)
}

impl Transport for Ros1 {
    fn dropped(&self) -> u64 {
        self.lagged.load(Ordering::Relaxed)
    }

    fn wait(&mut self, timeout: Duration) -> Result<()> {
        match self.rx.recv_timeout(timeout) {
            Ok(m) => self.queue(m),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                return Err(anyhow!("ROS 1: every subscription has ended"))
            }
        }
        Ok(())
    }

    /// Everything that has arrived, port by port in the ports' order (ROS 1 has no readiness
    /// to track: both kinds of drain take it all).
    fn drain(&mut self, _how: Drain, feed: &mut dyn FnMut(usize, Received)) {
        while let Ok(m) = self.rx.try_recv() {
            self.queue(m);
        }
        for (i, q) in self.queued.iter_mut().enumerate() {
            for m in q.drain(..) {
                feed(i, m);
            }
        }
    }

    fn send(&mut self, port: usize, msg: Outgoing) -> bool {
        let rt = &self.runtime;
        let r = match (self.pubs.get_mut(port), msg) {
            (Some(Pub::JointState(p, seq)), Outgoing::JointState(m)) => {
                *seq = seq.wrapping_add(1);
                rt.block_on(p.publish(&outgoing::joint_state(&m, *seq)))
            }
            (Some(Pub::Trajectory(p, seq)), Outgoing::Trajectory(m)) => {
                *seq = seq.wrapping_add(1);
                rt.block_on(p.publish(&outgoing::joint_trajectory(&m, *seq)))
            }
            (Some(Pub::Float64Array(p)), Outgoing::Float64Array(m)) => {
                rt.block_on(p.publish(&outgoing::float64_array(&m)))
            }
            (Some(Pub::Float32Array(p)), Outgoing::Float32Array(m)) => {
                rt.block_on(p.publish(&outgoing::float32_array(&m)))
            }
            (Some(Pub::Str(p)), Outgoing::String(m)) => {
                rt.block_on(p.publish(&outgoing::string(&m)))
            }
            _ => {
                error!("no publisher of that type on output port {port}");
                return false;
            }
        };
        r.is_ok()
    }
}

/// Subscribe port `i` and spawn the task that forwards its messages, converted, to `tx`.
async fn subscribe(
    node: &NodeHandle,
    runtime: &tokio::runtime::Runtime,
    i: usize,
    p: &InPort,
    tx: Sender<(usize, Received)>,
    lagged: Arc<AtomicU64>,
) -> Result<()> {
    let q = queue_size(p.kind);
    let t = p.topic.as_str();
    let err = |e| anyhow!("subscribing to {t}: {e}");
    match p.kind {
        InKind::Clock => {
            let s = node.subscribe::<r1::Clock>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::Clock(incoming::clock(&m))
            }));
        }
        InKind::Operator => {
            let s = node.subscribe::<sm1::String>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::Operator(incoming::string(&m))
            }));
        }
        InKind::Estop => {
            let s = node.subscribe::<sm1::Bool>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::Estop(incoming::bool(&m))
            }));
        }
        InKind::Cmd => {
            let s = node.subscribe::<g1::Twist>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::Cmd(incoming::twist(&m))
            }));
        }
        InKind::CmdStamped => {
            let s = node
                .subscribe::<g1::TwistStamped>(t, q)
                .await
                .map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::CmdStamped(incoming::twist_stamped(&m))
            }));
        }
        InKind::JointStates => {
            let s = node.subscribe::<s1::JointState>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::JointStates(incoming::joint_state(&m))
            }));
        }
        InKind::Imu => {
            let s = node.subscribe::<s1::Imu>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::Imu(incoming::imu(&m))
            }));
        }
        InKind::BaseHeight => {
            let s = node.subscribe::<n1::Odometry>(t, q).await.map_err(err)?;
            runtime.spawn(forward(s, i, tx, lagged, |m| {
                Incoming::BaseHeight(Box::new(incoming::odometry(&m)))
            }));
        }
    }
    info!(
        "ROS 1: subscribed {t} ({}/{})",
        p.kind.ty().0,
        p.kind.ty().1
    );
    Ok(())
}

/// Forward every message of `sub` to the loop until the node shuts down; a message that does
/// not decode is passed on as such (counted and logged by the router), a lag is counted.
async fn forward<T: RosMessageType>(
    mut sub: Subscriber<T>,
    port: usize,
    tx: Sender<(usize, Received)>,
    lagged: Arc<AtomicU64>,
    wrap: fn(T) -> Incoming,
) {
    while let Some(m) = sub.next().await {
        let r = match m {
            Ok(m) => Ok(wrap(m)),
            Err(e) => {
                let text = e.to_string();
                if let Some(n) = lagged_count(&text) {
                    lagged.fetch_add(n, Ordering::Relaxed);
                    continue;
                }
                Err(text)
            }
        };
        if tx.send((port, r)).is_err() {
            return; // the loop is gone
        }
    }
}

/// The messages a lagging subscriber skipped, from roslibrust's `SubscriberError::Lagged`
/// (the type is not exported, so its text is read: "you are too slow, N messages were
/// skipped"; the version is pinned, and the test below holds the text).
fn lagged_count(error: &str) -> Option<u64> {
    error
        .strip_prefix("you are too slow, ")?
        .strip_suffix(" messages were skipped")?
        .parse()
        .ok()
}

async fn advertise(node: &NodeHandle, p: &OutPort) -> Result<Pub> {
    let t = p.topic.as_str();
    let err = |e| anyhow!("advertising {t}: {e}");
    // queue 1 for targets (only the newest matters), 10 for state and debug; no latching
    let q = match p.kind {
        OutKind::JointCommands | OutKind::Trajectory(_) | OutKind::Forward => 1,
        _ => 10,
    };
    let pb = match p.kind {
        OutKind::JointCommands => {
            Pub::JointState(node.advertise(t, q, false).await.map_err(err)?, 0)
        }
        OutKind::Trajectory(_) => {
            Pub::Trajectory(node.advertise(t, q, false).await.map_err(err)?, 0)
        }
        OutKind::Forward => Pub::Float64Array(node.advertise(t, q, false).await.map_err(err)?),
        OutKind::State => Pub::Str(node.advertise(t, q, false).await.map_err(err)?),
        OutKind::Observation | OutKind::Action => {
            Pub::Float32Array(node.advertise(t, q, false).await.map_err(err)?)
        }
    };
    info!(
        "ROS 1: advertised {t} ({}/{})",
        p.kind.ty().0,
        p.kind.ty().1
    );
    Ok(pb)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lag_is_counted_and_anything_else_is_not() {
        assert_eq!(
            lagged_count("you are too slow, 17 messages were skipped"),
            Some(17)
        );
        assert_eq!(lagged_count("serde_rosmsg Error: unexpected end"), None);
    }

    #[test]
    fn a_loopback_master_is_told_apart() {
        assert!(is_loopback("http://127.0.0.1:11311"));
        assert!(is_loopback("http://localhost:11311/"));
        assert!(!is_loopback("http://reemc-1c:11311"));
        assert!(!is_loopback("http://10.68.0.1:11311"));
    }

    #[test]
    fn the_estop_queue_keeps_every_sample_a_burst_can_bring() {
        assert_eq!(queue_size(InKind::Estop), 1000);
        assert!(queue_size(InKind::JointStates) >= 1);
    }
}
