"""The shell around `Sim`: topics in and out, lockstep and real-time loops.

Physics lives in `sim_bridge.sim`; this module only converts snapshots to messages, validates
incoming commands (through `Sim.set_targets_by_name`) and paces the loop. The loops talk to a
`Transport`: ROS 2 over DDS (`BridgeIO`, here) or ROS 1 over TCPROS
(`sim_bridge.ros1_io.Ros1BridgeIO`, issue 32); lockstep, its timeouts and republishing are
the same code for both.
"""

from __future__ import annotations

import json
import logging
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from sim_bridge import msgs
from sim_bridge import profile as profiles
from sim_bridge.play import ScenarioPlay
from sim_bridge.profile import Profile
from sim_bridge.sim import CommandRejected, SensorSnapshot, Sim
from sim_bridge.timing import Pacer

log = logging.getLogger("sim_bridge")

TickHook = Callable[[Sim], None]

#: scenario: wall time between all peers matched and tick 0 (see Bridge.wait_for_peer)
SCENARIO_SETTLE_S = 0.2
MAX_RESET_HOLD_S = 10.0  # /sim/reset's hold_s: longer is a mistake, not a gantry
#: scenario: after a sensor dropout, wall time the IMU waits behind /joint_states (run_lockstep)
RESUME_HOLD_S = 0.05


# --------------------------------------------------------------------------------------------
# topics


@dataclass
class Topics:
    """ROS topic names (all can be remapped)."""

    joint_states: str = "/joint_states"
    imu: str = "/imu/data"
    joint_commands: str = "/joint_commands"
    left_ft: str = "/left_ankle_ft"
    right_ft: str = "/right_ankle_ft"
    clock: str = "/clock"
    ground_truth: str = "/sim/ground_truth"
    reset: str = "/sim/reset"
    variant: str = "/sim/variant"  # latched: the robot variant in force (JSON)
    cmd_vel: str = "/cmd_vel"  # written only when playing a scenario

    def remap(self, rules: list[str]) -> Topics:
        """Apply `from:=to` rules (from = a default name or a field name)."""
        out = Topics(**asdict(self))
        by_name = {v: k for k, v in asdict(self).items()}
        for rule in rules:
            if ":=" not in rule:
                raise ValueError(f"remap {rule!r}: expected from:=to")
            src, dst = (x.strip() for x in rule.split(":=", 1))
            key = src if src in asdict(self) else by_name.get(src)
            if key is None:
                raise ValueError(f"remap {rule!r}: unknown topic {src!r}; known {list(by_name)}")
            setattr(out, key, dst)
        return out


# --------------------------------------------------------------------------------------------
# snapshot -> messages (pure)


def _cov(std: float) -> list[float]:
    v = std * std
    return [v, 0.0, 0.0, 0.0, v, 0.0, 0.0, 0.0, v]


@dataclass
class Messages:
    joint_states: msgs.JointState
    imu: msgs.Imu
    left_ft: msgs.WrenchStamped
    right_ft: msgs.WrenchStamped
    ground_truth: msgs.Odometry
    clock: msgs.Clock


def snapshot_to_messages(
    snap: SensorSnapshot,
    gyro_std: float = 0.0,
    acc_std: float = 0.0,
    orientation_std: float = 0.0,
    world_frame: str = "world",
) -> Messages:
    stamp = msgs.time_from_ns(snap.time_ns)
    j = snap.joints
    js = msgs.JointState(
        header=msgs.Header(stamp=stamp, frame_id=""),
        name=list(j.names),
        position=j.position.tolist(),
        velocity=j.velocity.tolist(),
        effort=j.effort.tolist(),
    )
    imu = msgs.Imu(
        header=msgs.Header(stamp=stamp, frame_id=snap.imu.frame_id),
        orientation=msgs.quat_from_wxyz(snap.imu.orientation_wxyz),
        orientation_covariance=_cov(orientation_std),
        angular_velocity=msgs.vec3(snap.imu.angular_velocity),
        angular_velocity_covariance=_cov(gyro_std),
        linear_acceleration=msgs.vec3(snap.imu.linear_acceleration),
        linear_acceleration_covariance=_cov(acc_std),
    )

    def wrench(w: Any) -> msgs.WrenchStamped:
        return msgs.WrenchStamped(
            header=msgs.Header(stamp=stamp, frame_id=w.frame_id),
            wrench=msgs.Wrench(force=msgs.vec3(w.force), torque=msgs.vec3(w.torque)),
        )

    gt = snap.ground_truth
    p = gt.position
    odom = msgs.Odometry(
        header=msgs.Header(stamp=stamp, frame_id=world_frame),
        child_frame_id=snap.imu.frame_id,
        pose=msgs.PoseWithCovariance(
            pose=msgs.Pose(
                position=msgs.Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=msgs.quat_from_wxyz(gt.orientation_wxyz),
            )
        ),
        twist=msgs.TwistWithCovariance(
            twist=msgs.Twist(
                linear=msgs.vec3(gt.linear_velocity_base),
                angular=msgs.vec3(gt.angular_velocity_base),
            )
        ),
    )
    return Messages(
        js, imu, wrench(snap.left_foot), wrench(snap.right_foot), odom, msgs.Clock(clock=stamp)
    )


# --------------------------------------------------------------------------------------------
# stats and rate-limited warnings


@dataclass
class BridgeStats:
    mode: str = ""
    ticks: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    real_time_factor: float = 0.0
    commands_accepted: int = 0
    commands_dropped: int = 0  # fault injection
    commands_held: int = 0  # received while a reset's hold_s kept the reset pose
    commands_rejected: dict[str, int] = field(default_factory=dict)
    commands_clamped: int = 0
    commands_stale: int = 0  # lockstep: stamp of an earlier tick
    commands_future: int = 0  # lockstep: stamp ahead of the current tick
    lockstep_timeouts: int = 0
    lockstep_republished: int = 0
    commands_repeated: int = 0  # lockstep: a tick's answer sent again (after a republish)
    resets: int = 0
    command_age_ms_mean: float = 0.0  # real-time: sim time from sensor stamp to application
    command_age_ms_max: float = 0.0
    late_ticks: int = 0
    slips: int = 0
    lateness_p50_ms: float = 0.0
    lateness_p99_ms: float = 0.0
    lateness_max_ms: float = 0.0
    #: the robot played (Variant.to_dict) and the scenario, if one
    variant: dict[str, Any] = field(default_factory=dict)
    scenario: str = ""
    sensor_dropout_ticks: int = 0  # scenario fault: ticks whose sensors were not published
    command_drop_ticks: int = 0  # scenario fault: ticks whose answer was ignored
    cmd_vel_published: int = 0

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=2, sort_keys=True)


class RateLimitedWarning:
    """Logs a warning per key at most once per `interval_s`, counting what it suppressed."""

    def __init__(self, logger: logging.Logger, interval_s: float = 1.0) -> None:
        self.logger = logger
        self.interval = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warn(self, key: str, msg: str, *args: object) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.interval:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        n = self._suppressed.pop(key, 0)
        self._last[key] = now
        suffix = f" (+{n} similar suppressed)" if n else ""
        self.logger.warning(msg + suffix, *args)


# --------------------------------------------------------------------------------------------
# the transport


class Transport(Protocol):
    """What the loops need of a transport: publish a tick's messages, take the commands and
    resets that arrived, say who is connected. Messages are `sim_bridge.msgs`' on both sides;
    a transport converts them to its wire types. Implemented by `BridgeIO` (DDS) and
    `sim_bridge.ros1_io.Ros1BridgeIO` (ROS 1)."""

    topics: Topics
    #: command topic -> the joints its trajectory controller owns (empty: no controllers)
    trajectory_joints: dict[str, tuple[str, ...]]

    def publish(
        self,
        m: Messages,
        clock: bool = True,
        ground_truth: bool = True,
        sensors: bool = True,
        imu: bool = True,
    ) -> None: ...

    def publish_variant(self, variant_json: str) -> None: ...

    def publish_cmd_vel(self, cmd: tuple[float, float, float]) -> None: ...

    def take_all_commands(self, timeout_s: float = 0.0) -> list[tuple[str, Any]]:
        """(source, message): /joint_commands as ("", JointState), each trajectory controller
        as (its topic, JointTrajectory); waits up to timeout_s for the first."""
        ...

    def take_resets(self) -> list[msgs.String]: ...

    def matched_command_writers(self) -> int: ...

    def matched_sensor_readers(self) -> int: ...

    def matched_cmd_vel_readers(self) -> int: ...

    def diagnose(self) -> str:
        """Why no command writer is connected (a human sentence)."""
        ...

    def close(self, timeout_s: float = 3.0) -> bool:
        """Release the transport within `timeout_s`; False: it is stuck (leave with os._exit)."""
        ...


# --------------------------------------------------------------------------------------------
# DDS I/O


class BridgeIO:
    """Writers and readers of the bridge's ROS 2 topics (one participant, one ROS node)."""

    def __init__(
        self,
        domain_id: int,
        topics: Topics,
        node_name: str = "sim_bridge",
        namespace: str = "/",
        sensor_reliable: bool = False,
        rosout: bool = True,
        cmd_vel: bool = False,
        profile: Profile | None = None,
        joint_names: Sequence[str] = (),
    ) -> None:
        """`profile`: the robot interface spoken (profile.py; default: ours); `joint_names`
        (the model's) tell which joints each of its trajectory controllers owns."""
        from cyclonedds.core import WaitSet
        from cyclonedds.topic import Topic

        from sim_bridge import dds

        self.description = dds.configure_cyclone()
        self.profile = profile or profiles.get("default")
        self.domain_id = domain_id
        self.topics = topics
        self.namespace = namespace
        self.dp = dds.make_participant(domain_id)
        sq = dds.sensor_qos(reliable=sensor_reliable)

        def writer(ros_name: str, typ: type, qos: Any) -> Any:
            topic = Topic(self.dp, dds.dds_topic_name(ros_name, namespace), typ)
            return dds.make_writer(self.dp, topic, qos)

        self.w_joint_states = writer(topics.joint_states, msgs.JointState, sq)
        self.w_imu = writer(topics.imu, msgs.Imu, sq)
        self.w_left_ft = writer(topics.left_ft, msgs.WrenchStamped, sq)
        self.w_right_ft = writer(topics.right_ft, msgs.WrenchStamped, sq)
        self.w_ground_truth = writer(topics.ground_truth, msgs.Odometry, sq)
        self.w_clock = writer(topics.clock, msgs.Clock, dds.reliable_qos())
        # latched (transient local, reliable, last 1): a late joiner or a bag still learns it
        self.w_variant = writer(topics.variant, msgs.String, dds.discovery_qos())
        # a scenario's command script; reliable like the demo's (the node reads best effort)
        self.w_cmd_vel = writer(topics.cmd_vel, msgs.Twist, dds.reliable_qos()) if cmd_vel else None
        self.cmd_topic = dds.dds_topic_name(topics.joint_commands, namespace)
        # reliable like the node's writer (DESIGN §4); a little history so that a command split
        # over several partial messages is never overwritten before it is read
        self.r_commands = dds.Reader(
            self.dp, Topic(self.dp, self.cmd_topic, msgs.JointState), dds.reliable_qos(depth=16)
        )
        self.r_reset = dds.Reader(
            self.dp,
            Topic(self.dp, dds.dds_topic_name(topics.reset, namespace), msgs.String),
            dds.reliable_qos(depth=4),
        )
        # PAL: one JointTrajectory reader per leg controller (reliable like /joint_commands),
        # waited on together with /joint_commands
        self.trajectory_joints = self.profile.controller_joints(joint_names)
        self.r_trajectories = {
            t: dds.Reader(
                self.dp,
                Topic(self.dp, dds.dds_topic_name(t, namespace), msgs.JointTrajectory),
                dds.reliable_qos(depth=16),
            )
            for t in self.trajectory_joints
        }
        self._cmd_ws = WaitSet(self.dp)
        for r in (self.r_commands, *self.r_trajectories.values()):
            self._cmd_ws.attach(r._cond)
        self.rosout: dds.RosoutHandler | None = None
        writers = [
            self.w_joint_states,
            self.w_imu,
            self.w_left_ft,
            self.w_right_ft,
            self.w_ground_truth,
            self.w_clock,
            self.w_variant,
        ]
        if self.w_cmd_vel is not None:
            writers.append(self.w_cmd_vel)
        if rosout:
            self.rosout = dds.RosoutHandler(self.dp, node_name)
            self.rosout.setLevel(logging.INFO)
            logging.getLogger("sim_bridge").addHandler(self.rosout)
            writers.append(self.rosout.writer)
        self.graph = dds.GraphAnnouncer(self.dp, node_name, namespace)
        self.graph.announce(
            readers=[
                self.r_commands.reader,
                self.r_reset.reader,
                *(r.reader for r in self.r_trajectories.values()),
            ],
            writers=writers,
        )
        self._readers = [self.r_commands, self.r_reset, *self.r_trajectories.values()]
        self._writers = [*writers, self.graph.writer]
        self.closed = False

    def publish(
        self,
        m: Messages,
        clock: bool = True,
        ground_truth: bool = True,
        sensors: bool = True,
        imu: bool = True,
    ) -> None:
        if clock:
            self.w_clock.write(m.clock)
        if sensors:
            self.w_joint_states.write(m.joint_states)
            if imu:
                self.w_imu.write(profiles.imu_in_frame(m.imu, self.profile))
            self.w_left_ft.write(m.left_ft)
            self.w_right_ft.write(m.right_ft)
        if ground_truth:
            self.w_ground_truth.write(m.ground_truth)

    def publish_variant(self, variant_json: str) -> None:
        self.w_variant.write(msgs.String(data=variant_json))

    def publish_cmd_vel(self, cmd: tuple[float, float, float]) -> None:
        if self.w_cmd_vel is None:
            raise RuntimeError("BridgeIO was made without a /cmd_vel writer (cmd_vel=False)")
        self.w_cmd_vel.write(
            msgs.Twist(
                linear=msgs.Vector3(x=cmd[0], y=cmd[1], z=0.0),
                angular=msgs.Vector3(x=0.0, y=0.0, z=cmd[2]),
            )
        )

    def take_commands(self, timeout_s: float = 0.0) -> list[msgs.JointState]:
        return self.r_commands.take(timeout_s)

    def take_all_commands(self, timeout_s: float = 0.0) -> list[tuple[str, Any]]:
        """(source, message): /joint_commands as ("", JointState), each trajectory controller
        as (its topic, JointTrajectory); waits up to timeout_s for the first."""
        if not self.r_trajectories:
            return [("", c) for c in self.r_commands.take(timeout_s)]
        if timeout_s > 0.0:
            from cyclonedds.util import duration

            self._cmd_ws.wait(duration(microseconds=max(1, int(timeout_s * 1e6))))
        out: list[tuple[str, Any]] = [("", c) for c in self.r_commands.take(0.0)]
        for topic, r in self.r_trajectories.items():
            out += [(topic, t) for t in r.take(0.0)]
        return out

    def take_resets(self) -> list[msgs.String]:
        return self.r_reset.take(0.0)

    def matched_command_writers(self) -> int:
        """Writers on /joint_commands, plus one if every trajectory controller has one."""
        n = self.r_commands.matched_writers()
        if self.r_trajectories:
            n += min(r.matched_writers() for r in self.r_trajectories.values())
        return n

    def matched_sensor_readers(self) -> int:
        return int(self.w_joint_states.get_publication_matched_status().current_count)

    def matched_cmd_vel_readers(self) -> int:
        if self.w_cmd_vel is None:
            return 0
        return int(self.w_cmd_vel.get_publication_matched_status().current_count)

    def diagnose(self) -> str:
        from sim_bridge import dds

        return dds.diagnose_missing_writer(
            self.dp, self.cmd_topic, msgs.JointState.__idl_typename__, True, self.domain_id
        )

    def close(self, timeout_s: float = 3.0) -> bool:
        """Delete every DDS entity now, readers then writers then the participant, waiting at
        most `timeout_s`. False: Cyclone is stuck; the caller should leave with `os._exit`.

        Never left to `Entity.__del__` at interpreter shutdown: that is where the bridge hung in
        `dds_writer_close` (issue 15.1; why in `dds.close_entities`)."""
        from sim_bridge import dds

        if self.rosout is not None:
            logging.getLogger("sim_bridge").removeHandler(self.rosout)
            self.rosout = None
        if self.closed:
            return True
        self.closed = True
        return dds.close_entities(
            [self._cmd_ws, *dds.shutdown_order(self.dp, self._readers, self._writers)], timeout_s
        )


# --------------------------------------------------------------------------------------------
# the loops


@dataclass
class BridgeOptions:
    lockstep: bool = False
    lockstep_timeout_s: float = 0.5
    lockstep_republish_s: float = 0.1  # re-send tick k's sensors if no answer within this
    wait_for_peer_s: float = 10.0  # lockstep: wait this long for a command writer first
    rt_chunk_s: float = 0.005  # real-time: physics chunk between command polls
    report_every_s: float = 5.0  # real-time: log the real-time factor this often (sim s)
    publish_clock: bool = True
    publish_ground_truth: bool = True
    world_frame: str = "world"
    #: real time: (start, duration) sim-second windows whose sensors are not published (soak)
    sensor_dropouts: tuple[tuple[float, float], ...] = ()


def in_windows(t_s: float, windows: Sequence[tuple[float, float]]) -> bool:
    """t_s lies in one of the [start, start + duration) windows."""
    return any(t0 <= t_s < t0 + d for t0, d in windows)


class Bridge:
    def __init__(
        self,
        sim: Sim,
        io: Transport,
        options: BridgeOptions | None = None,
        play: ScenarioPlay | None = None,
    ) -> None:
        """`play`: a scenario to play (lockstep only): its faults and its /cmd_vel script; its
        variant and pushes are already in `sim` (play.scenario_sim_config)."""
        self.sim = sim
        self.io = io
        self.opt = options or BridgeOptions()
        self.play = play
        if play is not None and not self.opt.lockstep:
            raise ValueError("a scenario is played in lockstep only")
        self.stats = BridgeStats(
            mode="lockstep" if self.opt.lockstep else "realtime",
            variant=sim.variant.to_dict(),
            scenario=play.scenario.name if play is not None else "",
        )
        self._cmd_vel: tuple[float, float, float] | None = None
        self._commands_on = True
        self.hooks: list[TickHook] = []
        self.stop_event = threading.Event()
        self._warn = RateLimitedWarning(log)
        # command age (ms): running mean and max, constant memory however long the run
        self._age_sum_ms, self._age_n, self._age_max_ms = 0.0, 0, 0.0
        self._reset_seed = 0
        self._hold_until_ns = 0  # a reset's hold: commands are not applied before this sim time
        self._diagnosed = False

    # -- commands ------------------------------------------------------------------------------

    def handle_command(self, cmd: msgs.JointState, source: str = "") -> bool:
        """Validate and apply one command. Returns False if rejected."""
        if self.sim.time_ns < self._hold_until_ns:
            # a reset's hold: the robot keeps the reset pose (as a gantry would) while the
            # controller catches up; the command counts as received, not as applied
            self.stats.commands_held += 1
            return True
        try:
            out = self.sim.set_targets_by_name(cmd.name, cmd.position, cmd.velocity, cmd.effort)
        except CommandRejected as e:
            self._reject(e, source)
            return False
        if out.dropped:
            self.stats.commands_dropped += 1
            return True
        self.stats.commands_accepted += 1
        if out.clamped:
            self.stats.commands_clamped += 1
            self._warn.warn(
                "clamp", "targets outside the actuator range clamped for %s", list(out.clamped)
            )
        return True

    def _reject(self, e: CommandRejected, source: str) -> None:
        self.stats.commands_rejected[e.reason] = self.stats.commands_rejected.get(e.reason, 0) + 1
        topic = source or self.io.topics.joint_commands
        self._warn.warn(f"reject/{e.reason}/{topic}", "rejected %s: %s", topic, e)

    def _as_command(self, source: str, msg: Any) -> msgs.JointState | CommandRejected:
        """A message from `take_all_commands` as a JointState command (or why not)."""
        if not source:
            return msg
        try:
            return profiles.trajectory_command(msg, self.io.trajectory_joints[source])
        except CommandRejected as e:
            return e

    def handle_any(self, source: str, msg: Any) -> bool:
        """Validate and apply a /joint_commands JointState or a controller's JointTrajectory."""
        cmd = self._as_command(source, msg)
        if isinstance(cmd, CommandRejected):
            self._reject(cmd, source)
            return False
        return self.handle_command(cmd, source)

    def _answered(self, sources: set[str]) -> bool:
        """A lockstep tick is answered by a /joint_commands message, or by every trajectory
        controller of the profile (the legs come in one message each)."""
        if "" in sources:
            return True
        ctl = self.io.trajectory_joints
        return bool(ctl) and set(ctl) <= sources

    def _handle_resets(self) -> bool:
        """Apply /sim/reset requests; True if the sim was reset."""
        done = False
        for r in self.io.take_resets():
            try:
                spec = json.loads(r.data) if r.data.strip() else {}
                if not isinstance(spec, dict):
                    raise ValueError("expected a JSON object")
                seed = int(spec.get("seed", self._reset_seed))
                pose = {str(k): float(v) for k, v in dict(spec.get("pose", {})).items()}
                hold_s = float(spec.get("hold_s", 0.0))
                if not 0.0 <= hold_s <= MAX_RESET_HOLD_S:  # also refuses NaN
                    raise ValueError(f"hold_s must be within [0, {MAX_RESET_HOLD_S}] s")
                self.sim.reset(seed=seed, pose=pose or None)
                self._hold_until_ns = self.sim.time_ns + round(hold_s * 1e9)
            except (ValueError, TypeError, CommandRejected) as e:
                self._warn.warn("reset", "rejected /sim/reset %r: %s", r.data, e)
                continue
            self.stats.resets += 1
            done = True
            log.info("reset (seed %d, pose %s): sim time back to 0", seed, pose or "default")
        return done

    def reset(self, seed: int = 0, **kw: Any) -> None:
        self._reset_seed = seed
        self.sim.reset(seed=seed, **kw)

    # -- publishing ----------------------------------------------------------------------------

    def publish(self, snap: SensorSnapshot, sensors: bool = True, imu: bool = True) -> None:
        n = self.sim.noise
        m = snapshot_to_messages(
            snap, n.gyro_std, n.acc_std, n.orientation_std, self.opt.world_frame
        )
        kw = {} if imu else {"imu": False}  # (test doubles of BridgeIO need not know `imu`)
        self.io.publish(
            m,
            clock=self.opt.publish_clock,
            ground_truth=self.opt.publish_ground_truth,
            sensors=sensors,
            **kw,
        )

    def publish_variant(self) -> None:
        """The robot in force, once, latched (a bag then says which robot it came from)."""
        self.io.publish_variant(self.sim.variant.to_json())

    def _publish_cmd_vel(self, t_ns: int) -> None:
        """The scenario's command for the tick stamped t_ns (sent before its sensors)."""
        if self.play is None:
            return
        self._cmd_vel = self.play.command(t_ns / 1e9)
        self.io.publish_cmd_vel(self._cmd_vel)
        self.stats.cmd_vel_published += 1

    def _after_tick(self) -> None:
        self.stats.ticks += 1
        for h in self.hooks:
            h(self.sim)

    # -- lockstep ------------------------------------------------------------------------------

    def wait_for_peer(self) -> bool:
        end = time.monotonic() + self.opt.wait_for_peer_s
        while time.monotonic() < end and not self.stop_event.is_set():
            if (
                self.io.matched_command_writers() > 0
                and self.io.matched_sensor_readers() > 0
                and (self.play is None or self.io.matched_cmd_vel_readers() > 0)
            ):
                if self.play is not None:
                    # a scenario's tick-0 /cmd_vel is best effort to the node: give the reader's
                    # side of discovery (which may trail our match) a moment; wall time only
                    time.sleep(SCENARIO_SETTLE_S)
                return True
            time.sleep(0.01)
        ok = self.io.matched_command_writers() > 0
        if not ok:
            log.warning("lockstep: %s", self.io.diagnose())
        return ok

    def run_lockstep(
        self, max_ticks: int | None = None, duration_s: float | None = None
    ) -> BridgeStats:
        """Publish tick k, wait for the command stamped t_k (or time out), step; repeat."""
        sim, play = self.sim, self.play
        wall0 = time.perf_counter()
        ticks = 0
        dt_ns = sim.substeps * sim.timestep_ns
        self._publish_cmd_vel(sim.time_ns)
        dropped_last = False
        while not self.stop_event.is_set():
            if max_ticks is not None and ticks >= max_ticks:
                break
            if duration_s is not None and ticks * sim.control_period_s >= duration_s - 1e-9:
                break
            if self._handle_resets():
                self._publish_cmd_vel(sim.time_ns)  # sim time is back at 0
            snap = sim.read_sensors()
            t_s = snap.time_ns / 1e9
            if play is None or play.sensors_on(t_s):
                self._commands_on = play is None or play.commands_on(t_s)
                if not self._commands_on:
                    self.stats.command_drop_ticks += 1
                # first tick after a dropout: /joint_states first, the IMU only when the node
                # has not answered within RESUME_HOLD_S. Sent together, whether the node saw
                # one stream alone (and judged the other stale) would depend on DDS timing; so
                # the node judges the gap the same way every run
                self.publish(snap, imu=not dropped_last)
                self._await_command(snap, imu_held=dropped_last)
                dropped_last = False
            else:
                # sensor dropout: nothing for the node to answer; the targets are held
                self.stats.sensor_dropout_ticks += 1
                self.publish(snap, sensors=False)
                dropped_last = True
            # after this tick's answer, before the next tick's sensors (play.py)
            self._publish_cmd_vel(snap.time_ns + dt_ns)
            sim.step_control_period()
            ticks += 1
            self._after_tick()
        self._finish(wall0, ticks * sim.control_period_s)
        return self.stats

    def _await_command(self, snap: SensorSnapshot, imu_held: bool = False) -> None:
        """`imu_held`: the tick's IMU sample is not out yet; it goes with the first re-send,
        after RESUME_HOLD_S (not counted as a republish)."""
        opt = self.opt
        t_ns = snap.time_ns
        start = time.perf_counter()
        deadline = start + opt.lockstep_timeout_s
        next_republish = (
            start + opt.lockstep_republish_s if opt.lockstep_republish_s > 0 else math.inf
        )
        if imu_held:
            next_republish = start + RESUME_HOLD_S
        answered: set[tuple] = set()  # this tick's commands applied (a repeat is not re-applied)
        sources: set[str] = set()  # who answered: "" (/joint_commands) or a controller topic

        def apply(source: str, msg: Any) -> None:
            cmd = self._as_command(source, msg)
            if isinstance(cmd, CommandRejected):
                key: tuple = (source, str(cmd))
            else:
                # values as bytes: a NaN never equals itself, so a repeated NaN answer would
                # otherwise be applied (and rejected) twice
                vals = (cmd.position, cmd.velocity, cmd.effort)
                key = (source, tuple(cmd.name), *(np.asarray(v, float).tobytes() for v in vals))
            sources.add(source)
            if key in answered:
                self.stats.commands_repeated += 1
                return
            answered.add(key)
            if not self._commands_on:  # scenario fault: the answer is ignored
                return
            # a rejected answer still answers this tick
            if isinstance(cmd, CommandRejected):
                self._reject(cmd, source)
            else:
                self.handle_command(cmd, source)

        while not self._answered(sources):
            now = time.perf_counter()
            if now >= deadline:
                self.stats.lockstep_timeouts += 1
                self._warn.warn(
                    "timeout",
                    "lockstep: no /joint_commands stamped %.3f s within %.3f s; keeping previous "
                    "targets",
                    t_ns * 1e-9,
                    opt.lockstep_timeout_s,
                )
                return
            if now >= next_republish:
                # a best-effort sample may have been lost (or the peer joined late)
                # the same snapshot: re-reading would draw new noise and break determinism
                if self._cmd_vel is not None:  # this tick's command, in case it was lost too
                    self.io.publish_cmd_vel(self._cmd_vel)
                self.publish(snap)
                if imu_held:
                    imu_held = False
                else:
                    self.stats.lockstep_republished += 1
                next_republish = (
                    now + opt.lockstep_republish_s if opt.lockstep_republish_s > 0 else math.inf
                )
            wait = min(deadline, next_republish) - now
            for source, cmd in self.io.take_all_commands(wait):
                stamp = msgs.ns_from_time(cmd.header.stamp)
                if stamp < t_ns:
                    self.stats.commands_stale += 1
                    continue
                if stamp > t_ns:
                    self.stats.commands_future += 1
                    self._warn.warn(
                        "future",
                        "lockstep: command stamped %.6f s is ahead of tick %.6f s; ignored",
                        stamp * 1e-9,
                        t_ns * 1e-9,
                    )
                    continue
                apply(source, cmd)
        # partial commands for the same tick that are already here
        for source, cmd in self.io.take_all_commands(0.0):
            if msgs.ns_from_time(cmd.header.stamp) == t_ns:
                apply(source, cmd)
            else:
                self.stats.commands_stale += 1

    # -- real time -----------------------------------------------------------------------------

    def _chunk_steps(self) -> int:
        sub = self.sim.substeps
        dt = self.sim.control_period_s / sub
        best = 1
        for c in range(1, sub + 1):
            if sub % c == 0 and c * dt <= self.opt.rt_chunk_s + 1e-12:
                best = c
        return best

    def run_realtime(
        self, max_ticks: int | None = None, duration_s: float | None = None
    ) -> BridgeStats:
        """Step physics paced to the wall clock; poll commands between physics chunks."""
        sim, opt = self.sim, self.opt
        chunk = self._chunk_steps()
        pacer = Pacer(chunk * sim.control_period_s / sim.substeps)
        self.publish(sim.read_sensors())
        wall0 = pacer.start()
        window_wall, window_sim = wall0, sim.time_ns
        ticks = 0
        while not self.stop_event.is_set():
            if max_ticks is not None and ticks >= max_ticks:
                break
            if duration_s is not None and ticks * sim.control_period_s >= duration_s - 1e-9:
                break
            pacer.wait()
            if self._handle_resets():
                # sim time went back to 0: a window spanning it would report a wrong factor
                window_wall, window_sim = time.perf_counter(), sim.time_ns
            for source, cmd in self.io.take_all_commands(0.0):
                if self.handle_any(source, cmd):
                    self._note_age((sim.time_ns - msgs.ns_from_time(cmd.header.stamp)) * 1e-6)
            sim.step(chunk)
            if sim.n_steps % sim.substeps == 0:
                on = not in_windows(sim.time_s, opt.sensor_dropouts)
                if not on:
                    self.stats.sensor_dropout_ticks += 1
                self.publish(sim.read_sensors(), sensors=on)
                ticks += 1
                self._after_tick()
                if (sim.time_ns - window_sim) * 1e-9 >= opt.report_every_s:
                    self._diagnose_silence_once()
                    now = time.perf_counter()
                    rtf = (sim.time_ns - window_sim) * 1e-9 / (now - window_wall)
                    log.info(
                        "real-time factor %.3f over the last %.1f s (sim t=%.1f s, late ticks %d)",
                        rtf,
                        opt.report_every_s,
                        sim.time_s,
                        pacer.stats.late_ticks,
                    )
                    window_wall, window_sim = now, sim.time_ns
        wall_end = time.perf_counter()
        ps = pacer.summary()
        s = self.stats
        s.late_ticks, s.slips = ps.late_ticks, ps.slips
        s.lateness_p50_ms, s.lateness_p99_ms, s.lateness_max_ms = (
            ps.lateness_p50_ms,
            ps.lateness_p99_ms,
            ps.lateness_max_ms,
        )
        self._finish(wall0, ticks * sim.control_period_s, wall_end)
        return s

    def _diagnose_silence_once(self) -> None:
        """Real time: explain once why no command has arrived (pain point: silent waits)."""
        st = self.stats
        if self._diagnosed or st.commands_accepted or st.commands_dropped or st.commands_rejected:
            return
        self._diagnosed = True
        if self.io.matched_command_writers() == 0:
            log.warning("no /joint_commands yet; holding targets: %s", self.io.diagnose())
        else:
            log.warning("a /joint_commands writer is matched but has sent nothing yet")

    def _finish(self, wall0: float, sim_elapsed: float, wall_end: float | None = None) -> None:
        s = self.stats
        s.wall_time_s = (time.perf_counter() if wall_end is None else wall_end) - wall0
        s.sim_time_s = sim_elapsed
        s.real_time_factor = sim_elapsed / s.wall_time_s if s.wall_time_s > 0 else 0.0
        if self._age_n:
            s.command_age_ms_mean = self._age_sum_ms / self._age_n
            s.command_age_ms_max = self._age_max_ms

    def _note_age(self, age_ms: float) -> None:
        self._age_sum_ms += age_ms
        self._age_n += 1
        self._age_max_ms = max(self._age_max_ms, age_ms)

    def run(self, max_ticks: int | None = None, duration_s: float | None = None) -> BridgeStats:
        if self.opt.lockstep:
            return self.run_lockstep(max_ticks, duration_s)
        return self.run_realtime(max_ticks, duration_s)
