"""policy_node over ROS 1 (`--transport ros1`, issue 32) against Debian's real rosmaster, with
the stand-in over ROS 1 too (`sim_bridge --transport ros1`).

One private network namespace and one rosmaster serve the module (the `ros1_graph` fixture);
each test runs one `inner_*` function inside it (`Ros1Graph.run_inner`), starting the real
binaries through `reemc_tools.stack` and looking at them with Debian's `rostopic`/`rosnode`
and rospy.
"""

from __future__ import annotations

import json
import re
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from reemc_tools import stack
from sim_bridge import ros1

import _ros1

MODULE = "test_node_ros1"
ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "weights" / "reemc_walk_v2"
BATTERY = ROOT / "sim_bridge" / "sim_bridge" / "batteries" / "default.yaml"


def test_walks_in_lockstep_over_ros1_and_rosnode_lists_its_topics(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_walk_lockstep", timeout=240)
    assert "INNER OK" in out


def test_real_time_over_ros1_rostopic_hz_sees_50_hz(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_realtime", timeout=180)
    assert "INNER OK" in out


def test_no_master_is_a_clear_error_and_a_wrong_type_is_refused_by_name(ros1_graph):
    out = ros1_graph.run_inner(MODULE, "inner_faults", timeout=180)
    assert "INNER OK" in out


# ======================================================================
# inside the namespace


def _stack(d: Path) -> stack.Stack:
    return stack.Stack(stack.child_env(ros_distro=False), cwd=ROOT)


def _node(st: stack.Stack, d: Path, mode: str, *params: str) -> stack.Proc:
    argv = stack.node_argv(POLICY, mode, params, flags=["--transport", "ros1"])
    return st.node(argv, d / "node.log")


def _listen_state() -> tuple[list[dict[str, Any]], list[Any]]:
    """`/policy/state` (parsed) and `/joint_commands` as they come, from a rospy listener."""
    import rospy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    rospy.init_node("test_listener", disable_signals=True, disable_rostime=True)
    states: list[dict[str, Any]] = []
    commands: list[Any] = []
    lock = threading.Lock()

    def on_state(m: Any) -> None:
        with lock:
            states.append(json.loads(m.data))

    rospy.Subscriber("/policy/state", String, on_state, queue_size=None, tcp_nodelay=True)
    rospy.Subscriber("/joint_commands", JointState, commands.append, queue_size=None)
    return states, commands


def inner_walk_lockstep() -> None:
    """The demo's stand-in and v2 in lockstep over ROS 1: STANDING → WALKING at 1 m/s (the
    battery's nominal scenario, commands played by the bridge), no DAMPING, every tick
    answered; `rosnode info` lists the node's publications and subscriptions with their
    types."""
    _ros1.assert_in_graph()
    ros1.ensure()
    d = Path(tempfile.mkdtemp(prefix="node_ros1_"))
    states, commands = _listen_state()
    st = _stack(d)
    try:
        # as the preflight runs a scenario: the fall check on the ground truth, and the IMU
        # mount check off (the battery's noise and IMU axes are what it tests the policy on)
        _node(st, d, "lockstep", "base_height_topic=/sim/ground_truth", "imu_mount_check=off")
        _ros1.wait_registered("/policy_node", "/joint_commands")
        st.bridge(
            stack.bridge_argv(
                "--transport", "ros1", "--lockstep", "--wait-for-peer", "30",
                "--policy", str(POLICY), "--scenario", str(BATTERY),
                "--scenario-name", "nominal:0@fwd1.0", "--duration", "6",
                "--stats-json", str(d / "stats.json"),
            ),
            d / "bridge.log",
        )  # fmt: skip
        # rosnode info prints the master's view (publications, subscriptions), then asks the
        # node for its connections (getBusInfo), which roslibrust 0.26 does not serve (HTTP
        # 501): the lists are there, the command then fails (DEPLOYING §1, "not yet")
        r = subprocess.run(
            ["rosnode", "info", "/policy_node"], capture_output=True, text=True, timeout=30
        )
        info = r.stdout
        print("rosnode info exit", r.returncode, r.stderr.strip().splitlines()[-1:])
        rc = st[stack.BRIDGE].wait(timeout=180)
        assert rc == 0, (d / "bridge.log").read_text()[-4000:]
    finally:
        st.stop()
    log = (d / "node.log").read_text()
    stats = json.loads((d / "stats.json").read_text())
    pubs = info.split("Publications:")[1].split("Subscriptions:")[0]
    subs = info.split("Subscriptions:")[1].split("Services:")[0]
    for topic, typ in (
        ("/joint_commands", "sensor_msgs/JointState"),
        ("/policy/state", "std_msgs/String"),
        ("/policy/observation", "std_msgs/Float32MultiArray"),
        ("/policy/action", "std_msgs/Float32MultiArray"),
    ):
        assert f" * {topic} [{typ}]" in pubs, info
    for topic in ("/joint_states", "/imu/data", "/cmd_vel", "/policy/operator"):
        assert f" * {topic} [" in subs, info
    assert "ROS 1 node /policy_node registered with the master" in log, log[-3000:]
    assert "WALKING -> DAMPING" not in log and "-> DAMPING" not in log, log[-3000:]
    print("bridge stats:", {k: stats.get(k) for k in ("ticks", "lockstep_timeouts", "mode")})
    assert stats["ticks"] >= 290, stats  # 6 s at 50 Hz, tick 0 included
    assert stats.get("lockstep_timeouts", 0) == 0, stats
    modes = [s["mode"] for s in states]
    assert "WALKING" in modes, (modes[-5:], log[-3000:])
    last = states[-1]
    assert last["mode"] == "WALKING", last
    assert last["command"][0] > 0.5, last["command"]  # the scenario's 1 m/s, ramped
    assert len(commands) >= 290, len(commands)
    seqs = [c.header.seq for c in commands]
    assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs), "headers numbered"
    print("INNER OK")


def inner_realtime() -> None:
    """Real time on both sides: `rostopic hz` sees the node's `/joint_commands` at ~50 Hz and
    `rostopic echo` its state."""
    _ros1.assert_in_graph()
    ros1.ensure()
    d = Path(tempfile.mkdtemp(prefix="node_ros1_rt_"))
    st = _stack(d)
    try:
        st.bridge(
            stack.bridge_argv("--transport", "ros1", "--policy", str(POLICY), "--duration", "40"),
            d / "bridge.log",
        )
        _node(st, d, "realtime")
        _ros1.wait_registered("/policy_node", "/joint_commands")
        time.sleep(3.0)  # STANDING is publishing by now
        r = subprocess.run(
            ["timeout", "-s", "INT", "6", "rostopic", "hz", "-w", "50", "/joint_commands"],
            capture_output=True,
            text=True,
            timeout=30,
            check=False,
        )
        rates = [float(x) for x in re.findall(r"average rate: ([0-9.]+)", r.stdout)]
        assert rates, f"rostopic hz printed no rate:\n{r.stdout}\n{r.stderr}"
        print("rostopic hz /joint_commands:", rates)
        assert 45.0 <= rates[-1] <= 55.0, rates
        echo = _ros1.tool("rostopic", "echo", "-n", "1", "/policy/state")
        assert "data:" in echo and "mode" in echo, echo
        import rospy
        from std_msgs.msg import String

        rospy.init_node("test_state", disable_signals=True, disable_rostime=True)
        state = json.loads(rospy.wait_for_message("/policy/state", String, timeout=10).data)
        assert state["mode"] in ("STANDING", "WALKING"), state
        assert state["loop"]["transport_dropped"] == 0, state["loop"]
    finally:
        st.stop()
    print("INNER OK")


def inner_faults() -> None:
    """No master at ROS_MASTER_URI: exit non-zero within seconds, naming it. A publisher of
    another type on `/joint_states`: refused by name (md5sum), the node stays up."""
    _ros1.assert_in_graph()
    ros1.ensure()
    d = Path(tempfile.mkdtemp(prefix="node_ros1_faults_"))
    # 1: no master (a free port nothing listens on)
    env = stack.child_env(ros_distro=False)
    env["ROS_MASTER_URI"] = f"http://127.0.0.1:{stack.free_port()}"
    t0 = time.monotonic()
    r = subprocess.run(
        stack.node_argv(POLICY, "lockstep", flags=["--transport", "ros1"]),
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=ROOT,
        check=False,
    )
    took = time.monotonic() - t0
    assert r.returncode != 0, r.stderr[-2000:]
    assert "ROS_MASTER_URI" in r.stderr, r.stderr[-2000:]
    assert took < 20.0, f"{took:.1f} s to give up"
    print(f"no master: exit {r.returncode} after {took:.1f} s")
    # 2: a std_msgs/String publisher on /joint_states
    import rospy
    from std_msgs.msg import String

    rospy.init_node("wrong_type", disable_signals=True, disable_rostime=True)
    bad = rospy.Publisher("/joint_states", String, queue_size=10)
    st = _stack(d)
    try:
        node = _node(st, d, "lockstep")
        _ros1.wait_registered("/policy_node", "/joint_commands")
        end = time.monotonic() + 30
        log = ""
        while time.monotonic() < end:
            bad.publish(String(data="not a joint state"))
            log = (d / "node.log").read_text()
            if "md5" in log:
                break
            time.sleep(0.2)
        assert "/joint_states" in log and "md5" in log, log[-3000:]
        assert node.poll() is None, "the node stays up"
    finally:
        st.stop()
    print("INNER OK")
