"""The bridge's ROS 1 transport: the stand-in robot through rospy (issue 32).

`Ros1BridgeIO` is the ROS 1 implementation of `bridge.Transport` (the DDS one is
`bridge.BridgeIO`); the loops in `bridge.Bridge` (lockstep, real time, resets, scenarios) are
the same code for both. Debian's rospy (`sim_bridge.ros1.ensure()`) registers the node with
the master in `ROS_MASTER_URI`, kept on loopback (`ros1.configure_network`).

Topics, types and values are the DDS path's, converted field by field (`ros1.to_ros1`):
`/joint_states` (sensor_msgs/JointState, every joint), the IMU (`/imu/data` in base_link, or in
the pal profile `/base_imu` in the flipped `imu_link`, `profile.imu_in_frame`), the ankle
wrenches, `/sim/ground_truth` (nav_msgs/Odometry), `/clock` (rosgraph_msgs/Clock, unless
`--no-clock`), `/sim/variant` (std_msgs/String, latched), a scenario's `/cmd_vel`; in:
`/joint_commands` (sensor_msgs/JointState), in the pal profile also each leg controller's
`command` (trajectory_msgs/JointTrajectory), and `/sim/reset` (std_msgs/String).

Lockstep over ROS 1 is lockstep over DDS, unchanged:

* the bridge publishes tick k's sensors stamped t_k (sim time: `header.stamp` is the same
  value over both transports) and steps the physics only when the node's `/joint_commands`
  stamped exactly t_k (or every leg controller's trajectory stamped t_k) has arrived; stale
  and future stamps are counted and ignored; after `--lockstep-republish` without an answer it
  sends the same sensor messages again, after `--lockstep-timeout` it keeps the targets;
* no `/clock` is needed for it: the node's controller clock in lockstep is the sensor stamp.
  `/clock` is still published (as over DDS) for ROS 1 tools and `use_sim_time` nodes;
* ROS 1's `Header.seq` is set by rospy's publisher, incrementing by one per message on each
  topic (a republished tick gets a new seq, the same stamp); the node must match on the stamp;
* TCPROS is reliable and ordered per connection, so nothing replaces DDS's QoS: subscribers
  ask for `tcp_nodelay` (Nagle off on the node's side of the connection, as our publishers
  set it on ours) and keep an unbounded queue (`queue_size=None`), so an answer is never
  dropped; a callback only puts the message on a `queue.Queue` the loop waits on;
* a publisher that has just connected may lose its first messages (rospy's publisher answers
  the subscriber's handshake before it adds the connection), so the node should answer every
  sensor message, a republished tick's too, as over DDS: the bridge applies a repeated answer
  once (`commands_repeated`) and the republish recovers a lost first one.

rospy's `init_node` replaces the root logger's handlers with a file in `ROS_HOME/log`; they
are restored at once, so the bridge logs to stderr as over DDS, and (unless `--no-rosout`) the
`sim_bridge` logger is also forwarded to `/rosout` by rospy's own handler.
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import threading
import time
from collections import deque
from collections.abc import Sequence
from typing import Any

from sim_bridge import msgs, ros1
from sim_bridge import profile as profiles
from sim_bridge.bridge import Messages, Topics
from sim_bridge.profile import Profile

log = logging.getLogger("sim_bridge.ros1")

#: a publisher's per-connection queue (rospy drops the oldest past it): ~2 s of a tick's output
PUBLISH_QUEUE = 100


class Ros1BridgeIO:
    """Publishers and subscribers of the bridge's ROS 1 topics (one rospy node)."""

    def __init__(
        self,
        topics: Topics,
        node_name: str = "sim_bridge",
        namespace: str = "/",
        rosout: bool = True,
        cmd_vel: bool = False,
        profile: Profile | None = None,
        joint_names: Sequence[str] = (),
        master_timeout_s: float = 10.0,
    ) -> None:
        """Raises ros1.Ros1Unavailable (no Debian ROS 1), ros1.Ros1ConfigError (a network
        address off this host) or TimeoutError (no master answers within `master_timeout_s`)."""
        ros1.ensure()
        import rospy
        from geometry_msgs.msg import Twist, WrenchStamped
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import Imu, JointState
        from std_msgs.msg import String
        from trajectory_msgs.msg import JointTrajectory

        self.description = ros1.configure_network()
        self.master_uri = os.environ["ROS_MASTER_URI"]
        ros1.wait_for_master(self.master_uri, master_timeout_s)
        self.rospy = rospy
        self.profile = profile or profiles.get("default")
        self.topics = topics
        self.namespace = namespace
        argv = [node_name] + ([f"__ns:={namespace}"] if namespace.strip("/") else [])
        root = logging.getLogger()
        saved = (list(root.handlers), root.level)
        rospy.init_node(
            node_name,
            argv=argv,
            disable_signals=True,  # the CLI's SIGINT/SIGTERM handlers stop the loop
            disable_rosout=not rosout,
            disable_rostime=True,  # the bridge is the clock; it never reads rospy.Time
        )
        for h in list(root.handlers):
            root.removeHandler(h)
        for h in saved[0]:
            root.addHandler(h)
        root.setLevel(saved[1])
        # rospy's own INFO lines (topic bookkeeping) would now reach stderr: warnings only
        logging.getLogger("rospy").setLevel(logging.WARNING)
        self._rosout: logging.Handler | None = None
        if rosout:
            self._rosout = next(
                (
                    h
                    for h in logging.getLogger("rosout").handlers
                    if type(h).__name__ == "RosOutHandler"
                ),
                None,
            )
            if self._rosout is not None:
                logging.getLogger("sim_bridge").addHandler(self._rosout)

        def pub(name: str, typ: type, latch: bool = False) -> Any:
            return rospy.Publisher(
                name, typ, queue_size=PUBLISH_QUEUE, tcp_nodelay=True, latch=latch
            )

        self.p_joint_states = pub(topics.joint_states, JointState)
        self.p_imu = pub(topics.imu, Imu)
        self.p_left_ft = pub(topics.left_ft, WrenchStamped)
        self.p_right_ft = pub(topics.right_ft, WrenchStamped)
        self.p_ground_truth = pub(topics.ground_truth, Odometry)
        self.p_clock = pub(topics.clock, Clock)
        self.p_variant = pub(topics.variant, String, latch=True)
        self.p_cmd_vel = pub(topics.cmd_vel, Twist) if cmd_vel else None

        # (source, message): "" for /joint_commands, else the controller's topic
        self._commands: queue.Queue[tuple[str, Any]] = queue.Queue()
        self._resets: deque[msgs.String] = deque()

        def sub(name: str, typ: type, source: str | None) -> Any:
            def on_message(m: Any) -> None:
                try:
                    twin = ros1.from_ros1(m)
                except (TypeError, ValueError) as e:  # never raise in rospy's thread
                    log.warning("%s: message not understood: %s", name, e)
                    return
                if source is None:
                    self._resets.append(twin)
                else:
                    self._commands.put((source, twin))

            return rospy.Subscriber(name, typ, on_message, queue_size=None, tcp_nodelay=True)

        self.trajectory_joints = self.profile.controller_joints(joint_names)
        self.s_commands = sub(topics.joint_commands, JointState, "")
        self.s_reset = sub(topics.reset, String, None)
        self.s_trajectories = {t: sub(t, JointTrajectory, t) for t in self.trajectory_joints}
        self.closed = False

    # -- out -----------------------------------------------------------------------------------

    def publish(
        self,
        m: Messages,
        clock: bool = True,
        ground_truth: bool = True,
        sensors: bool = True,
        imu: bool = True,
    ) -> None:
        """The same messages, in the same order, as `BridgeIO.publish`."""
        if clock:
            self.p_clock.publish(ros1.to_ros1(m.clock))
        if sensors:
            self.p_joint_states.publish(ros1.to_ros1(m.joint_states))
            if imu:
                self.p_imu.publish(ros1.to_ros1(profiles.imu_in_frame(m.imu, self.profile)))
            self.p_left_ft.publish(ros1.to_ros1(m.left_ft))
            self.p_right_ft.publish(ros1.to_ros1(m.right_ft))
        if ground_truth:
            self.p_ground_truth.publish(ros1.to_ros1(m.ground_truth))

    def publish_variant(self, variant_json: str) -> None:
        self.p_variant.publish(ros1.to_ros1(msgs.String(data=variant_json)))

    def publish_cmd_vel(self, cmd: tuple[float, float, float]) -> None:
        if self.p_cmd_vel is None:
            raise RuntimeError("Ros1BridgeIO was made without a /cmd_vel publisher (cmd_vel=False)")
        self.p_cmd_vel.publish(
            ros1.to_ros1(
                msgs.Twist(
                    linear=msgs.Vector3(x=cmd[0], y=cmd[1], z=0.0),
                    angular=msgs.Vector3(x=0.0, y=0.0, z=cmd[2]),
                )
            )
        )

    # -- in ------------------------------------------------------------------------------------

    def take_commands(self, timeout_s: float = 0.0) -> list[msgs.JointState]:
        return [c for s, c in self.take_all_commands(timeout_s) if not s]

    def take_all_commands(self, timeout_s: float = 0.0) -> list[tuple[str, Any]]:
        """(source, message) as `BridgeIO.take_all_commands`: waits up to timeout_s for the
        first, then takes what else is there."""
        out: list[tuple[str, Any]] = []
        if timeout_s > 0.0:
            with contextlib.suppress(queue.Empty):
                out.append(self._commands.get(timeout=timeout_s))
        while True:
            try:
                out.append(self._commands.get_nowait())
            except queue.Empty:
                return out

    def take_resets(self) -> list[msgs.String]:
        out = []
        while self._resets:
            out.append(self._resets.popleft())
        return out

    # -- the graph -----------------------------------------------------------------------------

    def matched_command_writers(self) -> int:
        """Publishers connected on /joint_commands, plus one if every trajectory controller
        has one (as `BridgeIO`)."""
        n = int(self.s_commands.get_num_connections())
        if self.s_trajectories:
            n += min(int(s.get_num_connections()) for s in self.s_trajectories.values())
        return n

    def matched_sensor_readers(self) -> int:
        return int(self.p_joint_states.get_num_connections())

    def matched_cmd_vel_readers(self) -> int:
        return 0 if self.p_cmd_vel is None else int(self.p_cmd_vel.get_num_connections())

    def diagnose(self) -> str:
        """Why no publisher is connected on /joint_commands, from the master's view."""
        topic = self.s_commands.resolved_name
        want = self.s_commands.data_class
        head = (
            f"no publisher connected on {topic!r} (type {want._type}, md5 {want._md5sum}) "
            f"with the master at ROS_MASTER_URI={self.master_uri}."
        )
        try:
            pubs, _subs, _srvs = ros1.master_call(self.master_uri, "getSystemState")
            types = dict(ros1.master_call(self.master_uri, "getTopicTypes"))
        except (OSError, RuntimeError) as e:
            return f"{head} The master does not answer: {e}"
        by_topic = {t: nodes for t, nodes in pubs}
        if topic not in by_topic:
            others = sorted(t for t in by_topic if t != "/rosout")
            return f"{head} No node publishes it; published topics: {others}"
        typ = types.get(topic, "?")
        if typ != want._type:
            return f"{head} {by_topic[topic]} publish it as {typ!r}: a different type is refused"
        return (
            f"{head} {by_topic[topic]} publish it as {typ}: not connected yet, or refused "
            "(an md5sum mismatch is logged by rospy)"
        )

    def close(self, timeout_s: float = 3.0) -> bool:
        """Unregister every topic and shut rospy down, waiting at most `timeout_s`."""
        if self._rosout is not None:
            logging.getLogger("sim_bridge").removeHandler(self._rosout)
            self._rosout = None
        if self.closed:
            return True
        self.closed = True
        done = threading.Event()
        ends = [
            self.p_joint_states,
            self.p_imu,
            self.p_left_ft,
            self.p_right_ft,
            self.p_ground_truth,
            self.p_clock,
            self.p_variant,
            *([self.p_cmd_vel] if self.p_cmd_vel is not None else []),
            self.s_commands,
            self.s_reset,
            *self.s_trajectories.values(),
        ]

        def work() -> None:
            try:
                for e in ends:
                    with contextlib.suppress(Exception):
                        e.unregister()
                self.rospy.signal_shutdown("sim_bridge done")
            finally:
                done.set()

        threading.Thread(target=work, name="ros1-close", daemon=True).start()
        t0 = time.monotonic()
        ok = done.wait(timeout_s)
        log.debug("ROS 1 closed in %.3f s", time.monotonic() - t0)
        return ok
