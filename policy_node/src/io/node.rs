//! The ROS 2 node around [`Controller`]: the DDS participant (loopback only unless asked), ROS
//! parameters and `/rosout`, then one of two loops: real time (absolute deadlines) or lockstep
//! (one tick per sensor stamp). Each loop is wait → drain → decide → tick → publish; the
//! decisions are the runtime's ([`schedule`](crate::runtime::schedule),
//! [`clock`](crate::runtime::clock)), the DDS side is [`ports`](crate::io::ports). This file only
//! moves messages and time.

use crate::core::excitation::Phase as ExcitePhase;
use crate::core::safety::Mode;
use crate::core::tick::{Controller, Note};
use crate::io::ports::{wall_time, Pending, Ports};
use crate::runtime::clock::ControllerClock;
use crate::runtime::config::{DiscoveryRange, LoopMode, NodeConfig};
use crate::runtime::inbox::Inbox;
use crate::runtime::realtime::{self, InForce};
use crate::runtime::schedule::{Arrivals, Deadlines, Decision, Due, Lockstep, SensorState};
use anyhow::{anyhow, Context as _, Result};
use log::{error, info, warn};
use msgs::builtin_interfaces::Time;
use ros2_client::dds::rustdds::mio1::{Events, Poll};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::{Context, Node, NodeName, NodeOptions, ParameterValue};
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use crate::io::logger::Logger;
pub use crate::io::ports::topic_name;
pub use crate::runtime::schedule::LoopStats;

/// How long the lockstep loop waits for messages before looking at the state timer again.
const LOCKSTEP_WAIT: Duration = Duration::from_millis(50);

/// Run the node until `stop` is set. The controller is built (and the policy validated) before
/// any DDS entity exists.
pub fn run(
    cfg: NodeConfig,
    ctl: Controller,
    range: DiscoveryRange,
    domain: u16,
    stop: Arc<AtomicBool>,
    logger: &'static Logger,
) -> Result<()> {
    let mut node = start_node(&cfg, range, domain, logger)?;
    let contract = &ctl.policy().contract;
    let names: Vec<String> = contract.joint_names().map(String::from).collect();
    let period = Duration::from_secs_f64(contract.control_period_s);
    info!(
        "policy {:?}: {} joints, period {:.1} ms, mode {:?}, use_sim_time {}; subscribing {} {} {} {}; publishing {}",
        contract.name,
        names.len(),
        period.as_secs_f64() * 1e3,
        cfg.mode,
        cfg.use_sim_time,
        cfg.joint_states_topic,
        cfg.imu_topic,
        cfg.cmd_vel_topic,
        cfg.cmd_vel_stamped_topic,
        cfg.joint_commands_topic
    );
    let controllers = cfg.controllers(&names, contract.control_period_s)?;
    let mut ports = Ports::create(&mut node, &cfg, names, controllers)?;
    let poll = Poll::new()?;
    ports.register(poll.registry())?;
    // On the loop's own thread, now that the DDS threads exist (they keep the defaults).
    let realtime = realtime::apply(&cfg.realtime()?, &mut realtime::Linux);

    let start = Instant::now();
    let state_every = Duration::from_secs_f64(1.0 / cfg.state_rate_hz);
    let mut rt = Runtime {
        ctl,
        ports,
        poll,
        events: Events::with_capacity(64),
        pending: Pending::default(),
        stats: LoopStats::default(),
        state_every,
        last_state: start - state_every,
        stop,
        realtime,
    };
    let mut clock = ControllerClock::for_config(&cfg, start);
    let result = match cfg.mode {
        LoopMode::Realtime => realtime_loop(&mut rt, &mut clock, Deadlines::new(period, start)),
        LoopMode::Lockstep => {
            lockstep_loop(&mut rt, &mut clock, Lockstep::new(cfg.sensor_timeout_s))
        }
    };
    info!(
        "stopping: {} ticks, {} policy ticks, overruns {}",
        rt.ctl.counters().ticks,
        rt.ctl.counters().policy_ticks,
        rt.stats.overruns
    );
    result
}

/// Real time: tick on absolute deadlines with the newest samples.
///
/// Messages are drained as they arrive; the drain just before a tick takes only from the
/// subscriptions that a zero-timeout poll says have news, so an empty tick costs one syscall
/// rather than nine `take()`s (20–50 µs on the tick's start, measured). A full drain right
/// after each tick, off the critical path, bounds what a lost readiness event could delay to
/// one tick.
fn realtime_loop(
    rt: &mut Runtime,
    clock: &mut ControllerClock,
    mut deadlines: Deadlines,
) -> Result<()> {
    while rt.running() {
        rt.wait(deadlines.wait_timeout(Instant::now()))?;
        let at_deadline = match deadlines.rest(Instant::now()) {
            Some(rest) => {
                std::thread::sleep(rest); // then drain: the tick uses the newest samples
                true
            }
            None => Instant::now() >= deadlines.next(),
        };
        let (deadline, woke) = (deadlines.next(), Instant::now());
        if at_deadline {
            rt.wait(Duration::ZERO)?;
            rt.drain(clock, None, Drain::Pending);
        } else {
            rt.drain(clock, None, Drain::All);
        }
        let drained = Instant::now();
        let due = deadlines.due(drained, clock.ready(), &mut rt.stats);
        if due == (Due::WaitingForClock { first: true }) {
            warn!("use_sim_time: waiting for /clock before the first tick");
        }
        if due == Due::Tick {
            rt.stats
                .wake_late_us
                .add(woke.saturating_duration_since(deadline));
            rt.stats.drain_us.add(drained - woke);
            if rt.ctl.estop_pending() {
                rt.stats.estop_deadline_ticks += 1;
            }
            let now = clock.now(Instant::now());
            rt.tick(now, clock.output_stamp(wall_time()));
            rt.drain(clock, None, Drain::All);
        } else {
            rt.state_if_due(clock.now(Instant::now()));
        }
        // An engaged e-stop damps at once (issue 23): the tick that publishes DAMPING's
        // targets runs when the sample arrives, not at the next deadline.
        if clock.ready() && rt.ctl.estop_pending() {
            rt.stats.estop_ticks += 1;
            let now = clock.now(Instant::now());
            rt.tick(now, clock.output_stamp(wall_time()));
        }
    }
    Ok(())
}

/// Lockstep: tick when the peer's sensors for a new stamp are in; answer with that stamp.
fn lockstep_loop(
    rt: &mut Runtime,
    clock: &mut ControllerClock,
    mut lockstep: Lockstep,
) -> Result<()> {
    while rt.running() {
        rt.wait(LOCKSTEP_WAIT)?;
        let seen = rt.drain(clock, lockstep.answered(), Drain::All);
        match lockstep.decide(SensorState::of(&rt.ctl), seen) {
            Decision::Tick { now, stamp } => rt.tick(now, stamp),
            Decision::Repeat { stamp } => {
                if rt
                    .ports
                    .publish_joint_commands(&rt.ctl, stamp, &mut rt.stats)
                {
                    rt.stats.repeated_answers += 1;
                }
            }
            Decision::Wait => rt.state_if_due(clock.now(Instant::now())),
        }
    }
    Ok(())
}

/// Which subscriptions a drain takes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Drain {
    /// Every one (robust to a lost readiness event).
    All,
    /// Those the poll reported readable since they were last emptied.
    Pending,
}

/// What both loops work on.
struct Runtime {
    ctl: Controller,
    ports: Ports,
    poll: Poll,
    events: Events,
    /// Subscriptions the poll reported readable and no drain has emptied since.
    pending: Pending,
    stats: LoopStats,
    state_every: Duration,
    last_state: Instant,
    stop: Arc<AtomicBool>,
    /// The real-time settings in force (reported on `/policy/state`).
    realtime: InForce,
}

impl Runtime {
    fn running(&self) -> bool {
        !self.stop.load(Ordering::Relaxed)
    }

    /// Wait for messages (or `timeout`), noting which subscriptions have news; a signal only
    /// ends the wait early.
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

    /// Feed what arrived into the controller; `answered` is the last lockstep tick's stamp.
    fn drain(
        &mut self,
        clock: &mut ControllerClock,
        answered: Option<Time>,
        how: Drain,
    ) -> Arrivals {
        if how == Drain::All {
            self.pending = Pending::ALL;
        }
        let mut inbox = Inbox::new(&mut self.ctl, clock, answered);
        self.ports.drain(&mut inbox, &mut self.pending);
        inbox.seen
    }

    /// One tick at controller time `now`, its output stamped `stamp`; transitions are logged
    /// and go out on `/policy/state` at once.
    fn tick(&mut self, now: f64, stamp: Time) {
        let t0 = Instant::now();
        let report = self.ctl.tick(now);
        self.ports
            .publish_tick(&self.ctl, &report, stamp, &mut self.stats);
        self.stats.max_tick_us = self.stats.max_tick_us.max(t0.elapsed().as_micros() as u64);
        for t in &report.transitions {
            if t.to == Mode::Damping {
                warn!("{t}");
            } else {
                info!("{t}");
            }
        }
        let notes = self.ctl.take_notes();
        for n in &notes {
            match n {
                Note::MountCheck(v) if !v.allows_walk() => warn!("{n}"),
                Note::ImuFrame { .. } => error!("{n}"),
                Note::ExcitationRefused(_) | Note::Excitation(ExcitePhase::Aborted) => warn!("{n}"),
                _ => info!("{n}"),
            }
        }
        if !report.transitions.is_empty() || !notes.is_empty() {
            self.publish_state(now);
        } else {
            self.state_if_due(now);
        }
    }

    fn state_if_due(&mut self, now: f64) {
        if self.last_state.elapsed() >= self.state_every {
            self.publish_state(now);
        }
    }

    fn publish_state(&mut self, now: f64) {
        self.ports
            .publish_state(&self.ctl, now, &self.stats, &self.realtime);
        self.last_state = Instant::now();
    }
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
