//! The node around [`Controller`]: its transport (DDS, [`dds`](crate::io::dds)), then one of
//! two loops: real time (absolute deadlines) or lockstep (one tick per sensor stamp). Each loop
//! is wait → drain → decide → tick → publish; the decisions are the runtime's
//! ([`schedule`](crate::runtime::schedule), [`clock`](crate::runtime::clock)), what the
//! messages do is [`ports`](crate::io::ports)'. This file only moves messages and time.

use crate::core::excitation::Phase as ExcitePhase;
use crate::core::safety::Mode;
use crate::core::tick::{Controller, Note};
use crate::core::trajectory::ControllerMap;
use crate::io::dds::Dds;
use crate::io::ports::{self, wall_time, Drain, Router, Transport};
use crate::io::ros1::Ros1;
use crate::runtime::clock::ControllerClock;
use crate::runtime::config::{DiscoveryRange, LoopMode, NodeConfig, TransportKind};
use crate::runtime::inbox::Inbox;
use crate::runtime::realtime::{self, InForce};
use crate::runtime::schedule::{Arrivals, Deadlines, Decision, Due, Lockstep, SensorState};
use anyhow::Result;
use log::{error, info, warn};
use msgs::builtin_interfaces::Time;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use crate::io::logger::Logger;
pub use crate::runtime::schedule::LoopStats;

/// How long the lockstep loop waits for messages before looking at the state timer again.
const LOCKSTEP_WAIT: Duration = Duration::from_millis(50);

/// Run the node until `stop` is set. The controller (and the trajectory `controllers` of its
/// joints) are built, and the policy validated, before any DDS entity exists.
pub fn run(
    cfg: NodeConfig,
    ctl: Controller,
    controllers: ControllerMap,
    range: DiscoveryRange,
    domain: u16,
    stop: Arc<AtomicBool>,
    logger: &'static Logger,
) -> Result<()> {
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
        cfg.topics.joint_states_topic,
        cfg.topics.imu_topic,
        cfg.topics.cmd_vel_topic,
        cfg.topics.cmd_vel_stamped_topic,
        cfg.topics.joint_commands_topic
    );
    let (inputs, outputs) = (ports::inputs(&cfg), ports::outputs(&cfg, &controllers)?);
    let router = Router::new(&cfg, inputs.clone(), &outputs, names, controllers);
    match cfg.transport {
        TransportKind::Dds => {
            let transport = Dds::start(&cfg, range, domain, logger, &inputs, &outputs)?;
            serve(cfg, ctl, router, transport, stop)
        }
        TransportKind::Ros1 => {
            let transport = Ros1::start(&cfg, range, &inputs, &outputs)?;
            serve(cfg, ctl, router, transport, stop)
        }
    }
}

/// The loop of `cfg.mode` over `transport` until `stop` is set.
fn serve<T: Transport>(
    cfg: NodeConfig,
    ctl: Controller,
    router: Router,
    transport: T,
    stop: Arc<AtomicBool>,
) -> Result<()> {
    let period = Duration::from_secs_f64(ctl.policy().contract.control_period_s);
    // On the loop's own thread, now that the DDS threads exist (they keep the defaults).
    let realtime = realtime::apply(&cfg.realtime.settings()?, &mut realtime::Linux);

    let start = Instant::now();
    let state_every = Duration::from_secs_f64(1.0 / cfg.state_rate_hz);
    let mut rt = Runtime {
        ctl,
        router,
        transport,
        stats: LoopStats::default(),
        state_every,
        last_state: start - state_every,
        stop,
        realtime,
    };
    let mut clock = ControllerClock::for_config(&cfg, start);
    let result = match cfg.mode {
        LoopMode::Realtime => realtime_loop(&mut rt, &mut clock, Deadlines::new(period, start)),
        LoopMode::Lockstep => lockstep_loop(
            &mut rt,
            &mut clock,
            Lockstep::new(cfg.safety.sensor_timeout_s),
        ),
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
    rt: &mut Runtime<impl Transport>,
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
    rt: &mut Runtime<impl Transport>,
    clock: &mut ControllerClock,
    mut lockstep: Lockstep,
) -> Result<()> {
    while rt.running() {
        rt.wait(LOCKSTEP_WAIT)?;
        let seen = rt.drain(clock, lockstep.answered(), Drain::All);
        match lockstep.decide(SensorState::of(&rt.ctl), seen) {
            Decision::Tick { now, stamp } => rt.tick(now, stamp),
            Decision::Repeat { stamp } => {
                if rt.router.publish_joint_commands(
                    &mut rt.transport,
                    &rt.ctl,
                    stamp,
                    &mut rt.stats,
                ) {
                    rt.stats.repeated_answers += 1;
                }
            }
            Decision::Wait => rt.state_if_due(clock.now(Instant::now())),
        }
    }
    Ok(())
}

/// What both loops work on.
struct Runtime<T: Transport> {
    ctl: Controller,
    router: Router,
    transport: T,
    stats: LoopStats,
    state_every: Duration,
    last_state: Instant,
    stop: Arc<AtomicBool>,
    /// The real-time settings in force (reported on `/policy/state`).
    realtime: InForce,
}

impl<T: Transport> Runtime<T> {
    fn running(&self) -> bool {
        !self.stop.load(Ordering::Relaxed)
    }

    /// Wait for messages (or `timeout`); a signal only ends the wait early.
    fn wait(&mut self, timeout: Duration) -> Result<()> {
        self.transport.wait(timeout)
    }

    /// Feed what arrived into the controller; `answered` is the last lockstep tick's stamp.
    fn drain(
        &mut self,
        clock: &mut ControllerClock,
        answered: Option<Time>,
        how: Drain,
    ) -> Arrivals {
        let mut inbox = Inbox::new(&mut self.ctl, clock, answered);
        self.router.drain(&mut self.transport, &mut inbox, how);
        inbox.seen
    }

    /// One tick at controller time `now`, its output stamped `stamp`; transitions are logged
    /// and go out on `/policy/state` at once.
    fn tick(&mut self, now: f64, stamp: Time) {
        let t0 = Instant::now();
        let report = self.ctl.tick(now);
        self.router.publish_tick(
            &mut self.transport,
            &self.ctl,
            &report,
            stamp,
            &mut self.stats,
        );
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
        self.stats.transport_dropped = self.transport.dropped();
        self.router.publish_state(
            &mut self.transport,
            &self.ctl,
            now,
            &self.stats,
            &self.realtime,
        );
        self.last_state = Instant::now();
    }
}
