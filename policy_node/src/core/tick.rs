//! One control step, combining the contract, observation builder, gait clock, MLP, command
//! filter and safety state machine. No I/O and no clock reads: the caller passes the time
//! (`now`, seconds on one clock for everything), so a tick is deterministic and testable.
//!
//! The node feeds messages in with `on_*` as they arrive and calls [`Controller::tick`] once per
//! control period (real-time mode) or once per new sensor stamp (lockstep mode).

use crate::core::command::{CommandError, CommandFilter, CommandParams};
use crate::core::contract::Policy;
use crate::core::excitation::{
    Excitation, ExcitationParams, ExcitationStatus, Phase as ExcitePhase, Situation,
};
use crate::core::gait_clock::{GaitClock, Support};
use crate::core::imu::{tilt_rad, ImuSample};
use crate::core::imu_check::{CheckStatus, MountCheck, Verdict};
use crate::core::imu_mount::ImuMount;
use crate::core::mlp::Mlp;
use crate::core::observation::{
    imu_sample_in_base, JointMapper, JointSample, ObservationBuilder, ObservationInputs,
    SensorError,
};
use crate::core::safety::{
    action_to_targets_into, clamp_targets, DampingBehavior, Mode, ModeMachine, Operator, Reason,
    Refusal, Request, SafetyParams, Transition,
};
use crate::core::stand::Stand;
use crate::core::target_rate::{RateCounters, RateLimiter};
use msgs::builtin_interfaces::Time;
use msgs::sensor_msgs::{Imu, JointState};
use serde::Serialize;

pub use crate::core::stand::SNAP_SAMPLES;

/// Counters for the status topic.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    pub ticks: u64,
    pub policy_ticks: u64,
    pub joint_msgs: u64,
    pub imu_msgs: u64,
    pub cmd_msgs: u64,
    pub rejected_joint_msgs: u64,
    pub rejected_imu_msgs: u64,
    pub rejected_cmd_msgs: u64,
    /// Messages on any subscription that could not be decoded (e.g. a non-UTF-8 string).
    pub undecodable_msgs: u64,
    pub transitions: u64,
    /// E-stop samples that engaged it (from released), and that released it: every change.
    pub estop_engaged: u64,
    pub estop_released: u64,
    /// Operator requests refused (`walk` in DAMPING or while the e-stop is engaged, `reset`
    /// while it is engaged, `walk` after a failed IMU mount check, `excite` when not allowed).
    pub refused_requests: u64,
}

/// What a tick did. Targets, observation and action are read with the accessors.
#[derive(Debug, Clone, PartialEq)]
pub struct TickReport {
    pub mode: Mode,
    /// Mode changes during this tick, in order.
    pub transitions: Vec<Transition>,
    /// Targets were produced (read them with [`Controller::targets`]).
    pub has_targets: bool,
    /// The policy ran (observation and action are fresh).
    pub policy_ran: bool,
    /// Gait tick of the policy step that ran (k = 0 on the first WALKING tick).
    pub k: Option<u64>,
    /// Stamp of the joint sample the targets were computed from.
    pub sensor_stamp: Option<Time>,
}

#[derive(Debug, Clone)]
struct Stamped<T> {
    value: T,
    at: f64,
}

/// The whole controller state.
#[derive(Debug, Clone)]
pub struct Controller {
    policy: Policy,
    params: SafetyParams,
    mlp: Mlp,
    gait: GaitClock,
    obs_builder: ObservationBuilder,
    mapper: JointMapper,
    cmd: CommandFilter,
    /// STANDING's ramp, snap and start-up check (`stand.rs`).
    stand: Stand,

    machine: ModeMachine,
    joints: Option<Stamped<JointSample>>,
    imu: Option<Stamped<ImuSample>>,
    base_height: Option<Stamped<f64>>,
    /// Latest invalid sensor message, cleared by the next valid one of the same kind.
    joint_error: Option<SensorError>,
    imu_error: Option<SensorError>,
    /// The IMU frame in `base_link` (identity: it reports in `base_link`).
    imu_mount: ImuMount,
    /// How fast STANDING and WALKING targets may move; `None` = not limited.
    rate: Option<RateLimiter>,
    /// The identification's excitation (operator `excite`), played during STANDING.
    excitation: Excitation,
    /// What the excitation and the IMU check did since the node last took them (its log).
    notes: Vec<Note>,
    /// The e-stop relay's heartbeat (s; 0 = not watched) and when its last sample came.
    estop_timeout_s: f64,
    estop_heard: Option<f64>,
    /// A start-up check that cannot pass (set when the controller is built): `walk` refused.
    walk_refusal: Option<Refusal>,
    /// The IMU frame the configured mount is for (`imu_frame_id`; `None` = not checked), and
    /// the first other frame a sample named (latched: `walk` refused from then on).
    imu_frame: Option<String>,
    imu_frame_seen: Option<String>,

    k: u64,
    last_action: Vec<f32>,
    obs: Vec<f32>,
    action: Vec<f32>,
    targets: Vec<f64>,
    scratch: Vec<f64>,
    have_targets: bool,
    counters: Counters,
}

impl Controller {
    pub fn new(policy: Policy, params: SafetyParams, cmd_params: CommandParams) -> Controller {
        let c = &policy.contract;
        let n = c.joints.len();
        Controller {
            mlp: Mlp::new(&policy.weights),
            gait: GaitClock::new(c),
            obs_builder: ObservationBuilder::new(c),
            mapper: JointMapper::new(c),
            cmd: CommandFilter::new(c.commands, cmd_params),
            stand: Stand::new(c.joints.iter().map(|j| j.default).collect()),
            obs: vec![0.0; c.observation_size],
            action: vec![0.0; n],
            last_action: vec![0.0; n],
            targets: vec![0.0; n],
            scratch: vec![0.0; n],
            params,
            policy,
            machine: ModeMachine::new(),
            joints: None,
            imu: None,
            base_height: None,
            joint_error: None,
            imu_error: None,
            imu_mount: ImuMount::IDENTITY,
            rate: None,
            excitation: Excitation::new(ExcitationParams::default()),
            notes: Vec::new(),
            estop_timeout_s: 0.0,
            estop_heard: None,
            walk_refusal: None,
            imu_frame: None,
            imu_frame_seen: None,
            k: 0,
            have_targets: false,
            counters: Counters::default(),
        }
    }

    /// Refuse every `walk` for this reason (a start-up check that cannot run fails closed).
    pub fn with_walk_refusal(mut self, why: Refusal) -> Controller {
        self.walk_refusal = Some(why);
        self
    }

    /// The IMU's samples must name this frame (`header.frame_id`): the configured mount is
    /// for it. Another frame refuses `walk` from then on; empty = not checked.
    pub fn with_imu_frame(mut self, frame_id: &str) -> Controller {
        self.imu_frame = (!frame_id.is_empty()).then(|| frame_id.to_owned());
        self
    }

    /// Why every `walk` is refused now, whatever the mode: a start-up check that cannot run,
    /// or an IMU frame other than the configured one.
    pub fn walk_gate(&self) -> Option<Refusal> {
        self.walk_refusal
            .or(self.imu_frame_seen.as_ref().map(|_| Refusal::ImuFrame))
    }

    /// Watch the e-stop relay: no sample for `timeout_s` (none yet included) is a fault, as
    /// stale sensors are (a safety relay's heartbeat); 0 = not watched.
    pub fn with_estop_timeout(mut self, timeout_s: f64) -> Controller {
        self.estop_timeout_s = timeout_s;
        self
    }

    /// The IMU's mounting in `base_link`; readings are turned into the base frame with it.
    pub fn with_imu_mount(mut self, mount: ImuMount) -> Controller {
        self.imu_mount = mount;
        self
    }

    /// The excitation's parameters (off by default: `excite` is refused).
    pub fn with_excitation(mut self, params: ExcitationParams) -> Controller {
        self.excitation = Excitation::new(params);
        self
    }

    /// Check the IMU mount against the legs' gravity once STANDING holds the default pose.
    pub fn with_mount_check(mut self, check: Option<MountCheck>) -> Controller {
        self.stand.set_mount_check(check);
        self
    }

    /// Limit how fast STANDING and WALKING targets move (per joint, policy order).
    pub fn with_rate_limit(mut self, limiter: Option<RateLimiter>) -> Controller {
        self.rate = limiter;
        self
    }

    // ---- inputs ---------------------------------------------------------------------------

    /// A `JointState` arrived at `now`. Invalid messages are counted and remembered; the next
    /// tick treats them as a fault (DAMPING while active; WAITING stays WAITING).
    pub fn on_joint_state(&mut self, js: &JointState, now: f64) -> Result<(), SensorError> {
        self.counters.joint_msgs += 1;
        match self.mapper.convert(js) {
            Ok(s) => {
                self.joints = Some(Stamped { value: s, at: now });
                self.joint_error = None;
                Ok(())
            }
            Err(e) => {
                self.counters.rejected_joint_msgs += 1;
                self.joint_error = Some(e.clone());
                Err(e)
            }
        }
    }

    /// An `Imu` arrived at `now`.
    pub fn on_imu(&mut self, imu: &Imu, now: f64) -> Result<(), SensorError> {
        self.counters.imu_msgs += 1;
        if let Some(want) = &self.imu_frame {
            if self.imu_frame_seen.is_none() && imu.header.frame_id != *want {
                self.imu_frame_seen = Some(imu.header.frame_id.clone());
                self.notes.push(Note::ImuFrame {
                    expected: want.clone(),
                    got: imu.header.frame_id.clone(),
                });
            }
        }
        match imu_sample_in_base(imu, &self.imu_mount) {
            Ok(s) => {
                self.imu = Some(Stamped { value: s, at: now });
                self.imu_error = None;
                Ok(())
            }
            Err(e) => {
                self.counters.rejected_imu_msgs += 1;
                self.imu_error = Some(e.clone());
                Err(e)
            }
        }
    }

    /// A velocity command `(vx, vy, yaw_rate)` arrived at `now`.
    pub fn on_command(&mut self, raw: [f64; 3], now: f64) -> Result<(), CommandError> {
        let outcome = self.cmd.set(raw, now);
        self.count_command(outcome)
    }

    /// A TwistStamped command `(vx, vy, yaw_rate)` stamped `stamp` (controller clock) arrived
    /// at `now` (`CommandFilter::set_stamped`).
    pub fn on_command_stamped(
        &mut self,
        raw: [f64; 3],
        stamp: f64,
        now: f64,
    ) -> Result<(), CommandError> {
        let outcome = self.cmd.set_stamped(raw, stamp, now);
        self.count_command(outcome)
    }

    fn count_command(&mut self, outcome: Result<(), CommandError>) -> Result<(), CommandError> {
        self.counters.cmd_msgs += 1;
        outcome.inspect_err(|_| self.counters.rejected_cmd_msgs += 1)
    }

    /// A base height measurement (optional fall check) arrived at `now`. Non-finite is ignored.
    pub fn on_base_height(&mut self, height_m: f64, now: f64) {
        if height_m.is_finite() {
            self.base_height = Some(Stamped {
                value: height_m,
                at: now,
            });
        }
    }

    /// A message on some subscription could not be decoded; it is only counted.
    pub fn on_undecodable(&mut self) {
        self.counters.undecodable_msgs += 1;
    }

    /// An operator request, judged as it arrives (`ModeMachine::request`): the mode changes
    /// on the next tick; a refusal is counted.
    pub fn on_operator(&mut self, op: Operator) -> Request {
        if let (Operator::Walk, Some(why)) = (op, self.walk_gate()) {
            if self.pending_mode() != Mode::Damping && !self.machine.estop() {
                self.counters.refused_requests += 1;
                return Request::Refused(why);
            }
        }
        let refused_by_check = op == Operator::Walk
            && self.pending_mode() == Mode::Standing
            && self.stand.refuses_walk();
        let r = if refused_by_check {
            Request::Refused(Refusal::ImuMountCheck)
        } else {
            self.machine.request(op)
        };
        if matches!(r, Request::Refused(_)) {
            self.counters.refused_requests += 1;
        }
        r
    }

    /// The operator's `excite`: judged on the next tick (refused unless enabled, STANDING
    /// settled, sensors fresh; see `excitation.rs`). A refusal is counted there.
    pub fn on_excite(&mut self) {
        self.excitation.request();
    }

    /// An emergency-stop sample (std_msgs/Bool): engaged damps on the next tick at the latest,
    /// latched even if a release follows before it, and refuses `walk` and `reset` until it is
    /// released. Returns whether the state changed (every change is counted).
    pub fn on_estop(&mut self, engaged: bool) -> bool {
        let changed = self.machine.estop_sample(engaged);
        match (changed, engaged) {
            (true, true) => self.counters.estop_engaged += 1,
            (true, false) => self.counters.estop_released += 1,
            _ => {}
        }
        changed
    }

    /// An e-stop sample, engaged or not, arrived at controller time `now`: the relay is alive
    /// (`with_estop_timeout`).
    pub fn estop_heard(&mut self, now: f64) {
        self.estop_heard = Some(self.estop_heard.map_or(now, |t| t.max(now)));
    }

    /// An engaged e-stop sample awaits the next tick (which damps): the real-time loop ticks
    /// at once for it.
    pub fn estop_pending(&self) -> bool {
        self.machine.estop_pending()
    }

    // ---- outputs --------------------------------------------------------------------------

    pub fn mode(&self) -> Mode {
        self.machine.mode()
    }

    /// The mode the requests received since the last tick lead to (the next tick starts there).
    pub fn pending_mode(&self) -> Mode {
        self.machine.pending_mode()
    }

    /// The latest emergency-stop state.
    pub fn estop(&self) -> bool {
        self.machine.estop()
    }

    pub fn policy(&self) -> &Policy {
        &self.policy
    }

    pub fn params(&self) -> &SafetyParams {
        &self.params
    }

    /// The targets of the last tick, in policy order (finite and within limits), if any.
    pub fn targets(&self) -> Option<&[f64]> {
        self.have_targets.then_some(self.targets.as_slice())
    }

    /// The last observation fed to the policy.
    pub fn observation(&self) -> &[f32] {
        &self.obs
    }

    /// The last action `tanh(loc)` of the policy.
    pub fn action(&self) -> &[f32] {
        &self.action
    }

    /// The command in use (after clamping and rate limiting).
    pub fn command(&self) -> [f64; 3] {
        self.cmd.current()
    }

    pub fn counters(&self) -> Counters {
        Counters {
            transitions: self.machine.count(),
            ..self.counters
        }
    }

    pub fn last_transition(&self) -> Option<&Transition> {
        self.machine.last_transition()
    }

    /// Stamp of the newest valid joint sample.
    pub fn joint_stamp(&self) -> Option<Time> {
        self.joints.as_ref().map(|j| j.value.stamp)
    }

    /// The excitation's state.
    pub fn excitation(&self) -> ExcitationStatus {
        self.excitation.status()
    }

    /// What the excitation and the IMU check did since the last call (for the node's log).
    pub fn take_notes(&mut self) -> Vec<Note> {
        std::mem::take(&mut self.notes)
    }

    /// The IMU mount in use (corrected by `imu_mount_check: apply` once it has decided).
    pub fn imu_mount(&self) -> &ImuMount {
        &self.imu_mount
    }

    /// Stamp of the newest valid IMU sample.
    pub fn imu_stamp(&self) -> Option<Time> {
        self.imu.as_ref().map(|i| i.value.stamp)
    }

    /// A JSON-friendly snapshot for `/policy/state`.
    pub fn status(&self, now: f64) -> Status<'_> {
        let mode = self.mode();
        let phase = (mode == Mode::Walking && self.k > 0).then(|| self.gait.phase(self.k - 1));
        Status {
            policy: &self.policy.contract.name,
            mode,
            mode_since_s: self.machine.since(),
            time_s: now,
            k: (mode == Mode::Walking).then_some(self.k),
            phase,
            support: phase.map(|p| self.gait.support(p)),
            command: self.cmd.current(),
            command_stale: self.cmd.is_stale(now),
            joint_error: self.joint_error.as_ref().map(|e| e.to_string()),
            imu_error: self.imu_error.as_ref().map(|e| e.to_string()),
            last_transition: self.machine.last_transition(),
            counters: self.counters(),
            estop: self.machine.estop(),
            target_rate: self.rate.as_ref().map(RateLimiter::counters),
            excitation: self.excitation.status(),
            imu_mount_check: self.stand.mount_check().map(MountCheck::status),
            walk_refused: self.walk_gate(),
            imu_frame: self.imu_frame.as_deref(),
            imu_frame_seen: self.imu_frame_seen.as_deref(),
        }
    }

    // ---- the step -------------------------------------------------------------------------

    /// The first fault that forbids STANDING/WALKING, if any.
    fn fault(&self, now: f64) -> Option<Reason> {
        if let Some(e) = &self.joint_error {
            return Some(Reason::InvalidInput {
                detail: e.to_string(),
            });
        }
        if let Some(e) = &self.imu_error {
            return Some(Reason::InvalidInput {
                detail: e.to_string(),
            });
        }
        let timeout = self.params.sensor_timeout_s;
        match &self.joints {
            None => {
                return Some(Reason::StaleJoints {
                    age_s: f64::INFINITY,
                })
            }
            Some(j) if now - j.at > timeout => {
                return Some(Reason::StaleJoints { age_s: now - j.at })
            }
            _ => {}
        }
        match &self.imu {
            None => {
                return Some(Reason::StaleImu {
                    age_s: f64::INFINITY,
                })
            }
            Some(i) if now - i.at > timeout => return Some(Reason::StaleImu { age_s: now - i.at }),
            _ => {}
        }
        if self.estop_timeout_s > 0.0 {
            let age_s = self.estop_heard.map_or(f64::INFINITY, |at| now - at);
            if age_s > self.estop_timeout_s {
                return Some(Reason::StaleEstop { age_s });
            }
        }
        None
    }

    fn fall(&self, now: f64) -> Option<Reason> {
        let imu = &self.imu.as_ref()?.value;
        let tilt = tilt_rad(imu.projected_gravity());
        if tilt.is_nan() || tilt > self.params.max_tilt_rad {
            return Some(Reason::Fall {
                tilt_rad: tilt,
                max_tilt_rad: self.params.max_tilt_rad,
            });
        }
        if let Some(h) = &self.base_height {
            if now - h.at <= self.params.sensor_timeout_s && h.value < self.params.min_base_height_m
            {
                return Some(Reason::BaseTooLow {
                    height_m: h.value,
                    min_height_m: self.params.min_base_height_m,
                });
            }
        }
        None
    }

    fn start_walking(&mut self) {
        self.k = 0;
        self.last_action.fill(0.0);
        self.cmd.reset();
    }

    /// Run one control step at controller time `now` (s): the facts of this tick, the mode
    /// they lead to, the targets of that mode, then the excitation, the rate limit and the
    /// guard on what leaves.
    pub fn tick(&mut self, now: f64) -> TickReport {
        self.counters.ticks += 1;
        let mut transitions = Vec::new();
        let dt = self.policy.contract.control_period_s;

        // The mode first (safety.rs has the rules): the requests and e-stop samples since the
        // last tick, in their order, then the facts of this tick.
        self.machine.apply_pending(now, &mut transitions);
        let (fault, fall) = (self.fault(now), self.fall(now));
        let sensors_ok = fault.is_none() && fall.is_none();
        if self.machine.sensors(fault, fall, now, &mut transitions) {
            let pos = &self.joints.as_ref().expect("no fault ⇒ joints").value;
            self.stand.begin(&pos.position, &self.params);
        }
        let held = self.standing(now, sensors_ok, &mut transitions);

        // Targets of the mode.
        let (proposed, k) = match self.machine.mode() {
            Mode::Waiting => (false, None),
            Mode::Standing => {
                let elapsed = now - self.machine.since();
                self.stand.targets(elapsed, &self.params, &mut self.scratch);
                (true, None)
            }
            Mode::Walking => (true, Some(self.policy_step(now, dt))),
            Mode::Damping => (self.damping_targets(now), None),
        };
        self.excite(now, held, sensors_ok, proposed);

        // STANDING and WALKING targets move at most at the joints' rates; DAMPING's follow the
        // measured pose as they are (lagging behind a fall would push against it).
        if let Some(r) = self.rate.as_mut() {
            match self.machine.mode() {
                Mode::Standing | Mode::Walking if proposed => {
                    r.limit(&mut self.scratch, dt);
                }
                Mode::Waiting => r.reset(),
                _ => {}
            }
        }
        let policy_ran = self.guard(now, proposed, &mut transitions) && k.is_some();
        if self.mode() == Mode::Waiting {
            self.have_targets = false;
        }

        TickReport {
            mode: self.mode(),
            transitions,
            has_targets: self.have_targets,
            policy_ran,
            k,
            sensor_stamp: self.joints.as_ref().map(|j| j.value.stamp),
        }
    }

    /// STANDING's part of a tick (`stand.rs`): the snap, the IMU mount check while the
    /// default pose is held, and STANDING → WALKING unless something holds the walk. Returns
    /// how long the default pose has been held.
    fn standing(&mut self, now: f64, sensors_ok: bool, out: &mut Vec<Transition>) -> Option<f64> {
        let standing = self.machine.mode() == Mode::Standing;
        let q = sensors_ok
            .then(|| self.joints.as_ref().map(|j| j.value.position.as_slice()))
            .flatten();
        if self.stand.snap(standing, q, &self.params) {
            self.machine.skip_ramp();
        }
        let held = self.stand.held(standing, now, self.machine.since());
        let measured = sensors_ok
            .then(|| match (&self.imu, &self.joints) {
                (Some(i), Some(j)) => Some((i.value.projected_gravity(), &j.value.position[..])),
                _ => None,
            })
            .flatten();
        let plays = self.excitation.holds_walk();
        if let Some((v, corrected)) =
            self.stand
                .check_mount(held, plays, now, measured, &self.imu_mount)
        {
            if let Some(m) = corrected {
                // this tick's sample too, so a walk starting now sees the corrected base
                if let Some(imu) = self.imu.as_mut() {
                    imu.value = m.to_base(self.imu_mount.from_base(imu.value));
                }
                self.imu_mount = m;
            }
            self.notes.push(Note::MountCheck(v));
        }
        let gated = self.walk_gate().is_some();
        if !self.stand.holds_walk(plays, gated) && self.machine.stand(&self.params, now, out) {
            self.start_walking();
        }
        held
    }

    /// The excitation about the default pose while STANDING holds it (ended by anything that
    /// leaves STANDING: DAMPING's targets are left alone).
    fn excite(&mut self, now: f64, held: Option<f64>, sensors_ok: bool, proposed: bool) {
        let situation = Situation {
            standing: self.machine.mode() == Mode::Standing,
            settled: Stand::settled(held, &self.params),
            sensors_ok,
        };
        let offsets = if situation.standing && proposed {
            &mut self.scratch[..]
        } else {
            &mut []
        };
        let before = self.excitation.phase();
        if let Some(why) = self.excitation.tick(situation, now, offsets) {
            self.counters.refused_requests += 1;
            self.notes.push(Note::ExcitationRefused(why));
        }
        let after = self.excitation.phase();
        if after != before {
            self.notes.push(Note::Excitation(after));
        }
    }

    /// Only finite, clamped targets leave: the `proposed` ones become the targets, or a
    /// non-finite one damps and the previous (finite) targets stay. False when that happened.
    fn guard(&mut self, now: f64, proposed: bool, out: &mut Vec<Transition>) -> bool {
        if !proposed {
            return true;
        }
        if clamp_targets(&self.policy.contract, &mut self.scratch) {
            std::mem::swap(&mut self.targets, &mut self.scratch);
            self.have_targets = true;
            if let Some(r) = self.rate.as_mut() {
                r.follow(&self.targets);
            }
            true
        } else {
            self.machine.non_finite_target(now, out);
            false
        }
    }

    /// WALKING: observation, network, action → targets (in `scratch`); returns the gait tick.
    fn policy_step(&mut self, now: f64, dt: f64) -> u64 {
        let command = self.cmd.update(now, dt);
        let joints = &self.joints.as_ref().expect("walking ⇒ joints").value;
        let imu = &self.imu.as_ref().expect("walking ⇒ imu").value;
        let inputs = ObservationInputs {
            joints,
            imu,
            command,
            last_action: &self.last_action,
            clock: self.gait.inputs(self.k),
        };
        self.obs_builder.build(&inputs, &mut self.obs);
        self.mlp.act(&self.obs, &mut self.action);
        action_to_targets_into(
            &self.policy.contract,
            self.action.iter().map(|a| f64::from(*a)),
            &mut self.scratch,
        );
        self.last_action.copy_from_slice(&self.action);
        self.k += 1;
        self.counters.policy_ticks += 1;
        self.k - 1
    }

    /// DAMPING: follow the measured pose while joint data is fresh and valid (soften), else hold.
    fn damping_targets(&mut self, now: f64) -> bool {
        let fresh = self
            .joints
            .as_ref()
            .filter(|j| self.joint_error.is_none() && now - j.at <= self.params.sensor_timeout_s);
        match (self.params.damping, fresh) {
            (DampingBehavior::Soften, Some(j)) => {
                self.scratch.copy_from_slice(&j.value.position);
                true
            }
            _ if self.have_targets => {
                self.scratch.copy_from_slice(&self.targets);
                true
            }
            // Never commanded anything and no fresh data: nothing safe to send.
            _ => false,
        }
    }
}

/// Something the node logs (and publishes `/policy/state` for at once).
#[derive(Debug, Clone, PartialEq)]
pub enum Note {
    /// The excitation changed phase (running, done, aborted).
    Excitation(ExcitePhase),
    /// `excite` was refused, and why.
    ExcitationRefused(String),
    /// The IMU mount check decided.
    MountCheck(Verdict),
    /// An IMU sample named another frame than `imu_frame_id`.
    ImuFrame { expected: String, got: String },
}

impl std::fmt::Display for Note {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Note::Excitation(ExcitePhase::Running) => write!(f, "excitation: running"),
            Note::Excitation(ExcitePhase::Done) => write!(f, "excitation: done"),
            Note::Excitation(ExcitePhase::Aborted) => {
                write!(f, "excitation: aborted (the node left STANDING)")
            }
            Note::Excitation(ExcitePhase::Idle) => write!(f, "excitation: idle"),
            Note::ExcitationRefused(why) => write!(f, "operator request excite refused: {why}"),
            Note::ImuFrame { expected, got } => write!(
                f,
                "IMU frame check FAILED: samples name frame {got:?}, imu_mount is configured \
                 for {expected:?}: walk refused; fix imu_mount and imu_frame_id for this IMU"
            ),
            Note::MountCheck(Verdict::Pass { error_deg }) => write!(
                f,
                "IMU mount check: configured imu_mount agrees with gravity from the legs \
                 ({error_deg:.2} deg)"
            ),
            Note::MountCheck(Verdict::Fail {
                error_deg,
                limit_deg,
            }) => write!(
                f,
                "IMU mount check FAILED: gravity through the configured imu_mount is \
                 {error_deg:.2} deg off the legs' (limit {limit_deg:.2} deg): walk refused; \
                 fix imu_mount (launch_scripts/identify measures it) or set imu_mount_check"
            ),
            Note::MountCheck(Verdict::Applied {
                error_deg,
                corrected_rpy_rad: [r, p, y],
            }) => write!(
                f,
                "IMU mount check: corrected imu_mount by {error_deg:.2} deg to rpy [{r:.5}, \
                 {p:.5}, {y:.5}] rad (imu_mount_check: apply)"
            ),
            Note::MountCheck(Verdict::SolesNotFlat { mismatch_deg }) => write!(
                f,
                "IMU mount check FAILED: the soles are not both flat ({mismatch_deg:.2} deg \
                 apart), nothing to compare: walk refused"
            ),
        }
    }
}

/// `/policy/state` payload.
#[derive(Debug, Clone, Serialize)]
pub struct Status<'a> {
    pub policy: &'a str,
    pub mode: Mode,
    pub mode_since_s: f64,
    pub time_s: f64,
    pub k: Option<u64>,
    pub phase: Option<f64>,
    pub support: Option<Support>,
    pub command: [f64; 3],
    pub command_stale: bool,
    pub joint_error: Option<String>,
    pub imu_error: Option<String>,
    pub last_transition: Option<&'a Transition>,
    pub counters: Counters,
    /// The emergency stop is engaged.
    pub estop: bool,
    /// Target rate limit clips, when the limit is on.
    pub target_rate: Option<&'a RateCounters>,
    /// The identification's excitation (`excite`).
    pub excitation: ExcitationStatus,
    /// The start-up IMU mount check; `null` when off.
    pub imu_mount_check: Option<CheckStatus>,
    /// Why every `walk` is refused now (a check that cannot run, a wrong IMU frame), if so.
    pub walk_refused: Option<Refusal>,
    /// The IMU frame the mount is configured for, and the other one a sample named.
    pub imu_frame: Option<&'a str>,
    pub imu_frame_seen: Option<&'a str>,
}
