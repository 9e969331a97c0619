"""sim_bridge over ROS 1 (`--transport ros1`, issue 32) against Debian's real rosmaster.

One private network namespace and one rosmaster serve the whole module (the `ros1_graph`
fixture, `_ros1.graph`); each test runs one `inner_*` function of this module inside it
(`Ros1Graph.run_inner`), which starts the real `sim_bridge` CLI through `reemc_tools.stack` and
looks at it with Debian's `rostopic` and `rosnode`, or plays the policy node with rospy.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import yaml
from reemc_tools import stack
from sim_bridge import ros1

import _ros1

MODULE = "test_bridge_ros1"
PERIOD_NS = 20_000_000


def test_bridge_registers_and_rostopic_sees_it_at_50_hz(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_realtime", timeout=150)
    assert "INNER OK" in out


def test_lockstep_steps_only_on_the_answer_stamped_with_the_sensors(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_lockstep", timeout=150)
    assert "INNER OK" in out


def test_pal_profile_over_ros1_flipped_imu_and_leg_controllers(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_pal_lockstep", timeout=150)
    assert "INNER OK" in out


def test_bridge_refuses_a_master_off_loopback_and_names_an_unreachable_one(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_bad_master", timeout=120)
    assert "INNER OK" in out


# ======================================================================
# inside the namespace


def _start_bridge(*args: str) -> tuple[stack.Stack, Path]:
    """The bridge CLI over ROS 1 (its stats in the returned folder), in this graph."""
    d = Path(tempfile.mkdtemp(prefix="sim_bridge_ros1_"))
    st = stack.Stack(stack.child_env(ros_distro=False, rust_log=None), cwd=d)
    argv = stack.bridge_argv("--transport", "ros1", "--stats-json", str(d / "stats.json"), *args)
    st.bridge(argv, d / "bridge.log")
    return st, d


def _finish(st: stack.Stack, d: Path, timeout_s: float = 120.0) -> dict[str, Any]:
    p = st[stack.BRIDGE]
    try:
        rc = p.wait(timeout=timeout_s)
    finally:
        st.stop()
    log = (d / "bridge.log").read_text()
    assert rc == 0, f"sim_bridge exited {rc}:\n{log[-6000:]}"
    return json.loads((d / "stats.json").read_text())


def _ros_master() -> str:
    return os.environ["ROS_MASTER_URI"]


def _joint_names() -> list[str]:
    from sim_bridge.sim import Sim

    return list(Sim().joint_names)


def _default_pose() -> dict[str, float]:
    from sim_bridge.sim import Sim

    s = Sim()
    return dict(zip(s.joint_names, s.default_pose.tolist(), strict=True))


def inner_realtime() -> None:
    """Real time (the bridge's free-running mode: one tick of sensors every 20 ms of wall time):
    registered with the master, `rostopic hz` ~50 Hz, `rostopic echo` every joint,
    `rosnode info` its topics and types."""
    _ros1.assert_in_graph()
    st, d = _start_bridge("--duration", "25")
    try:
        _ros1.wait_registered("/sim_bridge", "/joint_states")
        # rostopic hz runs until interrupted: SIGINT after 6 s, it prints its windows
        r = subprocess.run(
            ["timeout", "-s", "INT", "6", "rostopic", "hz", "-w", "50", "/joint_states"],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        rates = [float(x) for x in re.findall(r"average rate: ([0-9.]+)", r.stdout)]
        assert rates, f"rostopic hz printed no rate:\n{r.stdout}\n{r.stderr}"
        print("rostopic hz /joint_states:", rates)
        assert 45.0 <= rates[-1] <= 55.0, rates

        echo = _ros1.tool("rostopic", "echo", "-n", "1", "/joint_states")
        js = yaml.safe_load(echo.split("\n---")[0])
        names = _joint_names()
        assert js["name"] == names  # every joint, in the model's order
        assert len(js["position"]) == len(js["velocity"]) == len(js["effort"]) == len(names)
        assert js["header"]["seq"] > 0
        assert (js["header"]["stamp"]["nsecs"] % PERIOD_NS) == 0  # a tick's sim time

        echo_imu = _ros1.tool("rostopic", "echo", "-n", "1", "/imu/data")
        imu = yaml.safe_load(echo_imu.split("\n---")[0])
        assert imu["header"]["frame_id"] == "base_link"
        assert 9.0 < imu["linear_acceleration"]["z"] < 10.6  # standing, gravity up in base_link

        info = _ros1.tool("rosnode", "info", "/sim_bridge")
        pubs = info.split("Publications:")[1].split("Subscriptions:")[0]
        subs = info.split("Subscriptions:")[1].split("Services:")[0]
        for topic, typ in (
            ("/joint_states", "sensor_msgs/JointState"),
            ("/imu/data", "sensor_msgs/Imu"),
            ("/left_ankle_ft", "geometry_msgs/WrenchStamped"),
            ("/right_ankle_ft", "geometry_msgs/WrenchStamped"),
            ("/sim/ground_truth", "nav_msgs/Odometry"),
            ("/clock", "rosgraph_msgs/Clock"),
            ("/sim/variant", "std_msgs/String"),
            ("/rosout", "rosgraph_msgs/Log"),
        ):
            assert f" * {topic} [{typ}]" in pubs, info
        # (the master knows a topic's type from its publishers: none here yet, "unknown type")
        assert " * /joint_commands [" in subs, info
        assert " * /sim/reset [" in subs, info
        # latched: a late subscriber still learns the robot played
        variant = _ros1.tool("rostopic", "echo", "-n", "1", "/sim/variant")
        assert "data:" in variant
    finally:
        st[stack.BRIDGE].send_signal(2)  # SIGINT: a clean stop, stats written
    stats = _finish(st, d)
    assert stats["mode"] == "realtime"
    assert stats["ticks"] > 100
    print("INNER OK")


def inner_lockstep() -> None:
    """A rospy node answers each /joint_states message on /joint_commands with its stamp; the
    bridge steps once per answer: 100 ticks, 100 accepted (a republished tick's repeated answer
    is not applied twice), no timeout. A future-stamped command is ignored; an answer held back
    0.3 s holds the next tick back as long."""
    _ros1.assert_in_graph()
    ros1.ensure()
    import rospy
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header

    pose = _default_pose()
    names, positions = list(pose), list(pose.values())
    rospy.init_node("test_node", disable_signals=True, disable_rostime=True)
    cmd = rospy.Publisher("/joint_commands", JointState, queue_size=100, tcp_nodelay=True)
    lock = threading.Lock()
    first_seen: dict[int, float] = {}  # stamp -> wall time first seen
    seqs: list[int] = []
    held: dict[str, float] = {}
    clocks: list[int] = []
    future_at, hold_at = 10 * PERIOD_NS, 50 * PERIOD_NS

    def answer(stamp: Any) -> None:
        cmd.publish(JointState(header=Header(stamp=stamp), name=names, position=positions))

    def on_js(m: Any) -> None:
        t = m.header.stamp.to_nsec()
        with lock:
            seqs.append(m.header.seq)
            again = t in first_seen
            if not again:
                first_seen[t] = time.monotonic()
        if again:
            # a republished tick: answered again (as the node does), but the held one only late
            if t != hold_at:
                answer(m.header.stamp)
            return
        if t == future_at:  # one tick ahead: counted, ignored
            ahead = rospy.Time(nsecs=t + PERIOD_NS)
            cmd.publish(JointState(header=Header(stamp=ahead), name=names, position=positions))
        if t == hold_at:

            def late() -> None:
                time.sleep(0.3)
                held["sent"] = time.monotonic()
                answer(m.header.stamp)

            threading.Thread(target=late, daemon=True).start()
            return
        answer(m.header.stamp)

    rospy.Subscriber("/joint_states", JointState, on_js, queue_size=None, tcp_nodelay=True)
    rospy.Subscriber("/clock", Clock, lambda c: clocks.append(c.clock.to_nsec()), queue_size=None)
    st, d = _start_bridge("--lockstep", "--ticks", "100", "--lockstep-timeout", "2.0")
    stats = _finish(st, d)
    rospy.signal_shutdown("done")
    print({k: stats[k] for k in ("ticks", "commands_accepted", "lockstep_timeouts")})
    assert stats["mode"] == "lockstep"
    assert stats["ticks"] == 100
    assert stats["commands_accepted"] == 100
    assert stats["lockstep_timeouts"] == 0
    assert stats["commands_future"] == 1
    assert sorted(first_seen) == [k * PERIOD_NS for k in range(100)]  # one tick per answer
    # the tick after the held answer came only after it (lockstep waited, did not time out)
    assert first_seen[hold_at + PERIOD_NS] > held["sent"]
    assert first_seen[hold_at + PERIOD_NS] - first_seen[hold_at] >= 0.3
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs), "seq increments per message"
    # /clock carries each tick's stamp too, from when our subscriber was connected (the bridge
    # waits for the command writer and the sensor reader only, as over DDS)
    assert clocks, "no /clock"
    assert {t for t in first_seen if t >= min(clocks)} <= set(clocks)
    print("INNER OK")


def inner_pal_lockstep() -> None:
    """`--profile pal`: the IMU on /base_imu in the flipped imu_link (gravity reads -z), none on
    /imu/data; each tick answered by the two leg controllers' JointTrajectory stamped t_k."""
    _ros1.assert_in_graph()
    ros1.ensure()
    import rospy
    from sensor_msgs.msg import Imu, JointState
    from std_msgs.msg import Header
    from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

    pose = _default_pose()
    legs = {side: [n for n in pose if n.startswith(f"leg_{side}_")] for side in ("left", "right")}
    rospy.init_node("test_pal_node", disable_signals=True, disable_rostime=True)
    ctl = {
        side: rospy.Publisher(
            f"/{side}_leg_controller/command", JointTrajectory, queue_size=100, tcp_nodelay=True
        )
        for side in legs
    }
    lock = threading.Lock()
    seen: set[int] = set()
    imus: list[Any] = []

    def on_js(m: Any) -> None:
        # every message answered, a republished tick's too (as the node does): rospy's
        # publisher adds a connection after the subscriber's handshake, so an answer sent at
        # once to a just-connected bridge can be lost; the bridge's republish recovers it
        with lock:
            seen.add(m.header.stamp.to_nsec())
        for side, joints in legs.items():
            point = JointTrajectoryPoint(
                positions=[pose[j] for j in joints], time_from_start=rospy.Duration(0, PERIOD_NS)
            )
            ctl[side].publish(
                JointTrajectory(
                    header=Header(stamp=m.header.stamp), joint_names=joints, points=[point]
                )
            )

    rospy.Subscriber("/joint_states", JointState, on_js, queue_size=None, tcp_nodelay=True)
    rospy.Subscriber("/base_imu", Imu, imus.append, queue_size=None, tcp_nodelay=True)
    st, d = _start_bridge("--profile", "pal", "--lockstep", "--ticks", "50")
    end = time.monotonic() + 60.0
    while not seen and time.monotonic() < end and st[stack.BRIDGE].poll() is None:
        time.sleep(0.01)
    pubs, _subs, _srvs = ros1.master_call(_ros_master(), "getSystemState")  # while it runs
    stats = _finish(st, d)
    rospy.signal_shutdown("done")
    print({k: stats[k] for k in ("ticks", "commands_accepted", "lockstep_timeouts")})
    assert stats["ticks"] == 50
    assert stats["commands_accepted"] == 100  # two controllers a tick
    assert stats["lockstep_timeouts"] == 0
    assert not stats["commands_rejected"]
    assert len(seen) == 50
    assert imus, "no /base_imu"
    assert all(m.header.frame_id == "imu_link" for m in imus)
    # imu_link is flipped about x: gravity reads -z once the robot has settled on its feet
    z = sorted(m.linear_acceleration.z for m in imus)
    assert -10.6 < z[len(z) // 2] < -9.0, z
    assert "/imu/data" not in dict(pubs)
    print("INNER OK")


def inner_bad_master() -> None:
    """No master at ROS_MASTER_URI: exit 2 within --master-timeout, naming it. A master off
    loopback: refused before any connection (exit 2), unless the network is allowed."""
    _ros1.assert_in_graph()
    nobody = ros1.master_uri(stack.free_port())
    base = [*stack.bridge_argv("--transport", "ros1", "--ticks", "1"), "--master-timeout", "1"]
    for uri, what in (
        (nobody, f"no ROS 1 master answered at ROS_MASTER_URI={nobody} within 1.0 s"),
        ("http://10.68.0.1:11311", "is not on loopback: ROS 1 would leave this host"),
    ):
        env = dict(os.environ, ROS_MASTER_URI=uri)
        t0 = time.monotonic()
        r = subprocess.run(base, capture_output=True, text=True, env=env, timeout=60, check=False)
        took = time.monotonic() - t0
        assert r.returncode == 2, (r.returncode, r.stderr[-3000:])
        assert what in r.stderr, r.stderr[-3000:]
        print(f"{uri}: exit 2 in {took:.1f} s")
        assert took < 30.0
    print("INNER OK")
