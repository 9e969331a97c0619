//! The ROS 2 node around [`Controller`]: DDS participant (loopback only unless asked), topics,
//! QoS, ROS parameters, `/rosout`, and the two loop modes. Everything that decides anything is
//! in the library's pure parts; this file only moves messages and time.

use crate::command::{from_twist, stamp_on_controller_clock, CommandError, RefusalLog};
use crate::config::{DiscoveryRange, LoopMode, NodeConfig};
use crate::safety::{Mode, Operator};
use crate::tick::{Controller, TickReport};
use anyhow::{anyhow, Context as _, Result};
use log::{debug, error, info, warn};
use msgs::builtin_interfaces::Time;
use msgs::geometry_msgs::{Twist, TwistStamped};
use msgs::nav_msgs::Odometry;
use msgs::rosgraph_msgs::Clock;
use msgs::sensor_msgs::{Imu, JointState};
use msgs::std_msgs::{Float32MultiArray, Float64MultiArray, Header, MultiArrayLayout};
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::qos::{History, WhenFull};
use ros2_client::{
    Context, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue, Publisher,
    QosProfile, RosoutRaw, Subscription,
};
use serde::Serialize;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

const SENSOR_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_best_effort()
    .history(History::KeepLast { depth: 10 });
const RELIABLE_IN_QOS: QosProfile = QosProfile::subscription_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 10 });
const COMMAND_OUT_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 1 });
const DEBUG_OUT_QOS: QosProfile = QosProfile::publisher_default()
    .reliability_reliable(WhenFull::Wait(Duration::from_millis(1)))
    .history(History::KeepLast { depth: 10 });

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

/// Forwards `log` records to stderr and, once the node exists, to `/rosout`.
pub struct Logger {
    stderr: env_logger::Logger,
    rosout: std::sync::OnceLock<ros2_client::NodeLoggingHandle>,
}

impl Logger {
    /// Install as the global logger (level from `RUST_LOG`, default info).
    pub fn install() -> &'static Logger {
        let stderr = env_logger::Builder::from_env(
            env_logger::Env::default().default_filter_or("info,rustdds=error,ros2_client=warn"),
        )
        .build();
        let level = stderr.filter();
        let me: &'static Logger = Box::leak(Box::new(Logger {
            stderr,
            rosout: std::sync::OnceLock::new(),
        }));
        if log::set_logger(me).is_ok() {
            log::set_max_level(level);
        }
        me
    }

    pub fn attach(&self, node: &Node) {
        let _ = self.rosout.set(node.logging_handle());
    }
}

impl log::Log for Logger {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        self.stderr.enabled(m)
    }

    fn log(&self, r: &log::Record<'_>) {
        if !self.stderr.matches(r) {
            return;
        }
        self.stderr.log(r);
        // Only our own records go to /rosout (not the DDS stack's chatter).
        if r.target().starts_with("policy_node") {
            if let Some(h) = self.rosout.get() {
                let level = match r.level() {
                    log::Level::Error => ros2_client::log::LogLevel::Error,
                    log::Level::Warn => ros2_client::log::LogLevel::Warn,
                    log::Level::Info => ros2_client::log::LogLevel::Info,
                    _ => ros2_client::log::LogLevel::Debug,
                };
                h.rosout_raw(
                    ros2_client::builtin_interfaces::Time::now(),
                    level,
                    h.base_name(),
                    &r.args().to_string(),
                    r.file().unwrap_or(""),
                    r.module_path().unwrap_or(""),
                    r.line().unwrap_or(0),
                );
            }
        }
    }

    fn flush(&self) {
        self.stderr.flush();
    }
}

struct Io {
    js: Subscription<JointState>,
    imu: Subscription<Imu>,
    cmd: Subscription<Twist>,
    cmd_stamped: Option<Subscription<TwistStamped>>,
    operator: Subscription<msgs::std_msgs::String>,
    height: Option<Subscription<Odometry>>,
    clock: Option<Subscription<Clock>>,
    joint_commands: Publisher<JointState>,
    forward: Option<Publisher<Float64MultiArray>>,
    state: Publisher<msgs::std_msgs::String>,
    observation: Publisher<Float32MultiArray>,
    action: Publisher<Float32MultiArray>,
}

/// Most samples taken from one subscription per loop iteration (bounds the work per wake-up).
/// How long before a real-time deadline the poll returns, to finish the wait with a precise
/// sleep (epoll rounds its timeout to whole milliseconds).
const EARLY_WAKE: Duration = Duration::from_micros(1500);
const MAX_DRAIN: usize = 1000;

const T_JS: Token = Token(0);
const T_IMU: Token = Token(1);
const T_CMD: Token = Token(2);
const T_CMDS: Token = Token(3);
const T_OP: Token = Token(4);
const T_H: Token = Token(5);
const T_CLOCK: Token = Token(6);

/// Counters of the loop itself.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LoopStats {
    pub overruns: u64,
    pub skipped_ticks: u64,
    pub publish_errors: u64,
    pub max_tick_us: u64,
    /// Lockstep: answers sent again because the peer re-sent a tick already answered.
    pub repeated_answers: u64,
}

/// Run the node until `stop` is set. The controller is built (and the policy validated) before
/// any DDS entity exists.
pub fn run(
    cfg: NodeConfig,
    mut ctl: Controller,
    range: DiscoveryRange,
    domain: u16,
    stop: Arc<AtomicBool>,
    logger: &'static Logger,
) -> Result<()> {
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

    let ns = cfg.namespace.clone();
    let topic = |t: &str,
                 pkg: &str,
                 ty: &str,
                 qos: &QosProfile|
     -> Result<ros2_client::dds::rustdds::Topic> {
        node.create_topic(&topic_name(t, &ns)?, MessageTypeName::new(pkg, ty), qos)
            .map_err(|e| anyhow!("topic {t}: {e:?}"))
    };
    let t_js = topic(
        &cfg.joint_states_topic,
        "sensor_msgs",
        "JointState",
        &SENSOR_QOS,
    )?;
    let t_imu = topic(&cfg.imu_topic, "sensor_msgs", "Imu", &SENSOR_QOS)?;
    let t_cmd = topic(&cfg.cmd_vel_topic, "geometry_msgs", "Twist", &SENSOR_QOS)?;
    let t_cmds = (!cfg.cmd_vel_stamped_topic.is_empty())
        .then(|| {
            topic(
                &cfg.cmd_vel_stamped_topic,
                "geometry_msgs",
                "TwistStamped",
                &SENSOR_QOS,
            )
        })
        .transpose()?;
    let t_op = topic(&cfg.operator_topic, "std_msgs", "String", &RELIABLE_IN_QOS)?;
    let t_h = (!cfg.base_height_topic.is_empty())
        .then(|| topic(&cfg.base_height_topic, "nav_msgs", "Odometry", &SENSOR_QOS))
        .transpose()?;
    // Our own /clock reader with the right type (ros2-client's built-in one declares
    // builtin_interfaces/Time, which a strict peer such as Cyclone does not match).
    let t_clock = cfg
        .use_sim_time
        .then(|| topic("/clock", "rosgraph_msgs", "Clock", &SENSOR_QOS))
        .transpose()?;
    let t_jc = topic(
        &cfg.joint_commands_topic,
        "sensor_msgs",
        "JointState",
        &COMMAND_OUT_QOS,
    )?;
    let t_fw = cfg
        .publish_forward_commands
        .then(|| {
            topic(
                &cfg.forward_commands_topic,
                "std_msgs",
                "Float64MultiArray",
                &COMMAND_OUT_QOS,
            )
        })
        .transpose()?;
    let t_state = topic(&cfg.state_topic, "std_msgs", "String", &DEBUG_OUT_QOS)?;
    let t_obs = topic(
        &cfg.observation_topic,
        "std_msgs",
        "Float32MultiArray",
        &DEBUG_OUT_QOS,
    )?;
    let t_act = topic(
        &cfg.action_topic,
        "std_msgs",
        "Float32MultiArray",
        &DEBUG_OUT_QOS,
    )?;

    let e = |what: &str| {
        let what = what.to_owned();
        move |e| anyhow!("{what}: {e:?}")
    };
    let mut io = Io {
        js: node
            .create_subscription(&t_js, Some(SENSOR_QOS))
            .map_err(e("subscribe joint states"))?,
        imu: node
            .create_subscription(&t_imu, Some(SENSOR_QOS))
            .map_err(e("subscribe imu"))?,
        cmd: node
            .create_subscription(&t_cmd, Some(SENSOR_QOS))
            .map_err(e("subscribe cmd_vel"))?,
        cmd_stamped: t_cmds
            .map(|t| node.create_subscription(&t, Some(SENSOR_QOS)))
            .transpose()
            .map_err(e("subscribe cmd_vel_stamped"))?,
        operator: node
            .create_subscription(&t_op, Some(RELIABLE_IN_QOS))
            .map_err(e("subscribe operator"))?,
        height: t_h
            .map(|t| node.create_subscription(&t, Some(SENSOR_QOS)))
            .transpose()
            .map_err(e("subscribe base height"))?,
        clock: t_clock
            .map(|t| node.create_subscription(&t, Some(SENSOR_QOS)))
            .transpose()
            .map_err(e("subscribe clock"))?,
        joint_commands: node
            .create_publisher(&t_jc, Some(COMMAND_OUT_QOS))
            .map_err(e("publish joint commands"))?,
        forward: t_fw
            .map(|t| node.create_publisher(&t, Some(COMMAND_OUT_QOS)))
            .transpose()
            .map_err(e("publish forward commands"))?,
        state: node
            .create_publisher(&t_state, Some(DEBUG_OUT_QOS))
            .map_err(e("publish state"))?,
        observation: node
            .create_publisher(&t_obs, Some(DEBUG_OUT_QOS))
            .map_err(e("publish observation"))?,
        action: node
            .create_publisher(&t_act, Some(DEBUG_OUT_QOS))
            .map_err(e("publish action"))?,
    };

    let mut poll = Poll::new()?;
    poll.registry()
        .register(&mut io.js, T_JS, Interest::READABLE)?;
    poll.registry()
        .register(&mut io.imu, T_IMU, Interest::READABLE)?;
    poll.registry()
        .register(&mut io.cmd, T_CMD, Interest::READABLE)?;
    if let Some(s) = io.cmd_stamped.as_mut() {
        poll.registry().register(s, T_CMDS, Interest::READABLE)?;
    }
    poll.registry()
        .register(&mut io.operator, T_OP, Interest::READABLE)?;
    if let Some(s) = io.height.as_mut() {
        poll.registry().register(s, T_H, Interest::READABLE)?;
    }
    if let Some(s) = io.clock.as_mut() {
        poll.registry().register(s, T_CLOCK, Interest::READABLE)?;
    }

    let names: Vec<String> = ctl
        .policy()
        .contract
        .joint_names()
        .map(String::from)
        .collect();
    let period = Duration::from_secs_f64(ctl.policy().contract.control_period_s);
    info!(
        "policy {:?}: {} joints, period {:.1} ms, mode {:?}, use_sim_time {}; subscribing {} {} {} {}; publishing {}",
        ctl.policy().contract.name,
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

    let mut stats = LoopStats::default();
    let mut events = Events::with_capacity(64);
    let state_every = Duration::from_secs_f64(1.0 / cfg.state_rate_hz);
    let mut last_state = Instant::now() - state_every;
    let mut next_deadline = Instant::now() + period;
    // Lockstep bookkeeping: controller clock = newest sensor stamp.
    let mut last_ticked: Option<Time> = None;
    let mut lock_now = 0.0f64;
    let start = Instant::now();

    // Latest /clock (use_sim_time); the real-time loop does not tick before the first one.
    let mut sim_time: Option<Time> = None;
    let mut clock_seen_at = Instant::now();
    let mut warned_no_clock = false;
    let clock_now = |sim_time: Option<Time>, lockstep_now: f64, clock_seen_at: Instant| -> f64 {
        match cfg.mode {
            LoopMode::Lockstep => lockstep_now,
            LoopMode::Realtime if cfg.use_sim_time => {
                // /clock comes from the simulator: when it stops, sim time stops and stale
                // sensors would never be noticed. Once /clock has been silent for longer than
                // the sensor timeout, controller time runs on with the wall clock.
                let silent = clock_seen_at.elapsed().as_secs_f64();
                let extra = if silent > cfg.sensor_timeout_s {
                    silent
                } else {
                    0.0
                };
                sim_time.map_or(0.0, |t| t.as_secs_f64()) + extra
            }
            LoopMode::Realtime => start.elapsed().as_secs_f64(),
        }
    };

    let mut refusals = RefusalLog::default();
    while !stop.load(Ordering::Relaxed) {
        let timeout = match cfg.mode {
            // epoll's timeout has millisecond granularity: wake early, sleep the rest precisely
            LoopMode::Realtime => next_deadline
                .saturating_duration_since(Instant::now())
                .saturating_sub(EARLY_WAKE),
            LoopMode::Lockstep => Duration::from_millis(50),
        };
        if let Err(e) = poll.poll(&mut events, Some(timeout)) {
            if e.kind() != std::io::ErrorKind::Interrupted {
                return Err(e.into());
            }
        }
        if cfg.mode == LoopMode::Realtime {
            let rem = next_deadline.saturating_duration_since(Instant::now());
            if !rem.is_zero() && rem <= EARLY_WAKE {
                std::thread::sleep(rem); // then drain: the tick uses the newest samples
            }
        }

        if let Some(s) = &io.clock {
            for _ in 0..MAX_DRAIN {
                match s.take() {
                    Ok(Some((m, _))) => {
                        if sim_time != Some(m.clock) {
                            clock_seen_at = Instant::now();
                        }
                        sim_time = Some(m.clock);
                    }
                    Ok(None) => break,
                    Err(err) => debug!("undecodable Clock: {err:?}"),
                }
            }
        }

        // Drain every subscription (edge-triggered): cheap when empty, robust to missed events.
        // Newest stamp of a rejected sensor message (lockstep answers it with a DAMPING tick).
        let mut rejected: Option<Time> = None;
        // Lockstep: the peer re-sends a tick's sensors when no answer came back (a sample, or
        // our answer, was lost, e.g. written before discovery matched the peer's reader).
        let mut resent: Option<Time> = None;
        for _ in 0..MAX_DRAIN {
            match io.js.take() {
                Ok(Some((m, _))) => {
                    if cfg.mode == LoopMode::Lockstep && last_ticked == Some(m.header.stamp) {
                        resent = last_ticked;
                    }
                    let t = if cfg.mode == LoopMode::Lockstep {
                        m.header.stamp.as_secs_f64()
                    } else {
                        clock_now(sim_time, lock_now, clock_seen_at)
                    };
                    if cfg.mode == LoopMode::Lockstep {
                        lock_now = lock_now.max(t);
                    }
                    if let Err(err) = ctl.on_joint_state(&m, t) {
                        debug!("rejected JointState: {err}");
                        rejected = rejected.max(Some(m.header.stamp));
                    }
                }
                Ok(None) => break,
                Err(err) => {
                    debug!("undecodable JointState: {err:?}");
                }
            }
        }
        for _ in 0..MAX_DRAIN {
            match io.imu.take() {
                Ok(Some((m, _))) => {
                    let t = if cfg.mode == LoopMode::Lockstep {
                        m.header.stamp.as_secs_f64()
                    } else {
                        clock_now(sim_time, lock_now, clock_seen_at)
                    };
                    if cfg.mode == LoopMode::Lockstep {
                        lock_now = lock_now.max(t);
                    }
                    if let Err(err) = ctl.on_imu(&m, t) {
                        debug!("rejected Imu: {err}");
                        rejected = rejected.max(Some(m.header.stamp));
                    }
                }
                Ok(None) => break,
                Err(err) => debug!("undecodable Imu: {err:?}"),
            }
        }
        while let Ok(Some((m, _))) = io.cmd.take() {
            let now = clock_now(sim_time, lock_now, clock_seen_at);
            let outcome = ctl.on_command(from_twist(&m), now);
            log_refusal(&mut refusals, &outcome);
        }
        if let Some(s) = &io.cmd_stamped {
            while let Ok(Some((m, _))) = s.take() {
                let now = clock_now(sim_time, lock_now, clock_seen_at);
                let ros_now = (!cfg.clock_is_ros_time()).then(wall_clock_s);
                let stamp = stamp_on_controller_clock(m.header.stamp.as_secs_f64(), now, ros_now);
                let outcome = ctl.on_command_stamped(from_twist(&m.twist), stamp, now);
                log_refusal(&mut refusals, &outcome);
            }
        }
        while let Ok(Some((m, _))) = io.operator.take() {
            match m.data.parse::<Operator>() {
                Ok(op) => {
                    info!("operator request: {op:?}");
                    ctl.on_operator(op);
                }
                Err(err) => warn!("{err}"),
            }
        }
        if let Some(s) = &io.height {
            while let Ok(Some((m, _))) = s.take() {
                ctl.on_base_height(
                    m.pose.pose.position.z,
                    clock_now(sim_time, lock_now, clock_seen_at),
                );
            }
        }

        // Decide whether to tick.
        let tick_at: Option<(f64, Option<Time>)> = match cfg.mode {
            LoopMode::Realtime => {
                let now_i = Instant::now();
                if now_i >= next_deadline {
                    let late = now_i - next_deadline;
                    if late > period {
                        let skipped = (late.as_nanos() / period.as_nanos()) as u64;
                        stats.overruns += 1;
                        stats.skipped_ticks += skipped;
                        next_deadline += period * (skipped as u32);
                    }
                    next_deadline += period;
                    if cfg.use_sim_time && sim_time.is_none() {
                        if !warned_no_clock {
                            warn!("use_sim_time: waiting for /clock before the first tick");
                            warned_no_clock = true;
                        }
                        None
                    } else {
                        Some((clock_now(sim_time, lock_now, clock_seen_at), None))
                    }
                } else {
                    None
                }
            }
            LoopMode::Lockstep => {
                let js = ctl.joint_stamp();
                let im = ctl.imu_stamp();
                let active = matches!(ctl.mode(), Mode::Standing | Mode::Walking);
                match (js, im) {
                    // invalid input while active: answer at once (the tick goes to DAMPING)
                    _ if active && rejected.is_some() && last_ticked < rejected => {
                        rejected.map(|s| (s.as_secs_f64(), Some(s)))
                    }
                    // a matched pair for a stamp not yet answered
                    (Some(a), Some(b)) if a == b && last_ticked != Some(a) => {
                        Some((a.as_secs_f64(), Some(a)))
                    }
                    // one stream ran ahead beyond the timeout: tick so staleness is detected
                    (Some(a), Some(b))
                        if last_ticked != Some(a.max(b))
                            && (a.as_secs_f64() - b.as_secs_f64()).abs() > cfg.sensor_timeout_s =>
                    {
                        Some((a.max(b).as_secs_f64(), Some(a.max(b))))
                    }
                    _ => None,
                }
            }
        };

        if let Some((now, stamp)) = tick_at {
            let t0 = Instant::now();
            let report = ctl.tick(now);
            if stamp.is_some() {
                last_ticked = stamp;
            }
            let header_stamp = stamp.unwrap_or_else(|| match (cfg.use_sim_time, sim_time) {
                (true, Some(t)) => t,
                _ => Time::from_nanos(node.time_now_not_simulated().to_nanos()),
            });
            publish_tick(&io, &ctl, &report, &names, header_stamp, &mut stats);
            stats.max_tick_us = stats.max_tick_us.max(t0.elapsed().as_micros() as u64);
            for t in &report.transitions {
                if t.to == Mode::Damping {
                    warn!("{t}");
                } else {
                    info!("{t}");
                }
            }
            if !report.transitions.is_empty() || last_state.elapsed() >= state_every {
                publish_state(&io, &ctl, now, &stats);
                last_state = Instant::now();
            }
        } else if let Some(stamp) = resent {
            // Answer the tick again, unchanged: ticking twice would break determinism.
            if publish_joint_commands(&io, &ctl, &names, stamp, &mut stats) {
                stats.repeated_answers += 1;
            }
        } else if last_state.elapsed() >= state_every {
            publish_state(
                &io,
                &ctl,
                clock_now(sim_time, lock_now, clock_seen_at),
                &stats,
            );
            last_state = Instant::now();
        }
    }
    info!(
        "stopping: {} ticks, {} policy ticks, overruns {}",
        ctl.counters().ticks,
        ctl.counters().policy_ticks,
        stats.overruns
    );
    Ok(())
}

fn publish_tick(
    io: &Io,
    ctl: &Controller,
    r: &TickReport,
    names: &[String],
    stamp: Time,
    stats: &mut LoopStats,
) {
    publish_joint_commands(io, ctl, names, stamp, stats);
    if let (Some(fw), Some(targets)) = (&io.forward, ctl.targets()) {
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
        if io.observation.publish(obs).is_err() || io.action.publish(act).is_err() {
            stats.publish_errors += 1;
        }
    }
}

/// The controller's current targets on /joint_commands, stamped with the sensor stamp they
/// answer. False when there are no targets yet.
fn publish_joint_commands(
    io: &Io,
    ctl: &Controller,
    names: &[String],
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
        name: names.to_vec(),
        position: targets.to_vec(),
        velocity: vec![],
        effort: vec![],
    };
    if io.joint_commands.publish(js).is_err() {
        stats.publish_errors += 1;
    }
    true
}

#[derive(Serialize)]
struct StateMsg<'a> {
    #[serde(flatten)]
    status: crate::tick::Status<'a>,
    #[serde(rename = "loop")]
    loop_stats: &'a LoopStats,
}

fn publish_state(io: &Io, ctl: &Controller, now: f64, stats: &LoopStats) {
    let msg = StateMsg {
        status: ctl.status(now),
        loop_stats: stats,
    };
    match serde_json::to_string(&msg) {
        Ok(data) => {
            let _ = io.state.publish(msgs::std_msgs::String { data });
        }
        Err(e) => error!("state JSON: {e}"),
    }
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

/// ROS time on the wall clock (seconds since the epoch), as publishers stamp headers.
fn wall_clock_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

#[cfg(test)]
mod tests {
    use super::*;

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
