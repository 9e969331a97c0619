"""sim_bridge over DDS, end to end, each scenario in a private network namespace.

Every test re-runs one `inner_*` function of this module inside
`unshare -n bash -c 'ip link set lo up; ...'` with its own ROS_DOMAIN_ID, so no
DDS packet can leave the host. The inner function starts the real `sim_bridge` CLI as
a subprocess and plays the policy node with the Cyclone twins from `sim_bridge.msgs`.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
from reemc_tools import proctree

HERE = Path(__file__).resolve().parent
IN_NETNS = os.environ.get("SIM_BRIDGE_TEST_NETNS") == "1"
DOMAINS = {
    "agree": 61,
    "determinism": 62,
    "realtime": 63,
    "timeout": 64,
    "refuse": 65,
    "viewer": 66,
}


def _netns_available() -> bool:
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return False
    r = subprocess.run(["unshare", "-n", "true"], capture_output=True, check=False)
    return r.returncode == 0


def run_in_netns(
    inner: str, domain: int, timeout: float = 240.0, module: str = "test_bridge_dds"
) -> str:
    if not _netns_available():
        pytest.skip("needs `unshare -n` (root or user namespaces) to keep DDS off the network")
    code = f"import sys; sys.path.insert(0, {str(HERE)!r}); import {module} as t; t.{inner}()"
    script = (
        "set -e; ip link set lo up; "
        f"export ROS_DOMAIN_ID={domain} SIM_BRIDGE_TEST_NETNS=1; unset CYCLONEDDS_URI; "
        f"exec nice -n 10 {shlex.quote(sys.executable)} -c {shlex.quote(code)}"
    )
    # a timeout ends the whole tree (bridge, node, ...), not only `unshare` (issue 15.2)
    r = proctree.run(
        ["unshare", "-n", "bash", "-c", script],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=HERE,
    )
    out = r.stdout + r.stderr
    assert r.returncode == 0, f"{inner} failed in the namespace:\n{out[-6000:]}"
    return out


# ======================================================================
# inside the namespace


def _assert_netns() -> None:
    assert IN_NETNS, "inner_* functions must run inside `unshare -n`"
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, check=True).stdout
    assert [ln.split(":")[1].strip() for ln in links.splitlines()] == ["lo"], links


class Bridge:
    """The sim_bridge CLI as a subprocess."""

    def __init__(self, *args: str) -> None:
        self.dir = Path(tempfile.mkdtemp(prefix="sim_bridge_test_"))
        self.stats_path = self.dir / "stats.json"
        self.log_path = self.dir / "bridge.log"
        self._log = self.log_path.open("w")
        self.proc = proctree.popen(
            [
                sys.executable,
                "-m",
                "sim_bridge.cli",
                "--stats-json",
                str(self.stats_path),
                *args,
            ],
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=self.dir,
        )

    def wait(self, timeout: float = 120.0) -> tuple[dict[str, Any], str]:
        try:
            rc = self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proctree.stop(self.proc, timeout_s=2.0)
            raise
        self._log.close()
        log = self.log_path.read_text()
        assert rc == 0, f"sim_bridge exited {rc}:\n{log}"
        return json.loads(self.stats_path.read_text()), log


class Node:
    """Plays the policy node: reads the bridge's topics, writes /joint_commands."""

    def __init__(self, name: str = "test_node") -> None:
        from cyclonedds.pub import DataWriter
        from cyclonedds.topic import Topic
        from sim_bridge import dds, msgs

        dds.configure_cyclone()
        self.msgs = msgs
        self.dp = dds.make_participant(dds.domain_id_from_env())

        def reader(name: str, typ: type, reliable: bool = False) -> dds.Reader:
            q = dds.reliable_qos(1000) if reliable else dds.sensor_qos(depth=1000)
            return dds.Reader(self.dp, Topic(self.dp, name, typ), q)

        self.js = reader("rt/joint_states", msgs.JointState)
        self.imu = reader("rt/imu/data", msgs.Imu)
        self.gt = reader("rt/sim/ground_truth", msgs.Odometry)
        self.lft = reader("rt/left_ankle_ft", msgs.WrenchStamped)
        self.rft = reader("rt/right_ankle_ft", msgs.WrenchStamped)
        self.clock = reader("rt/clock", msgs.Clock, reliable=True)
        self.cmd = DataWriter(
            self.dp,
            Topic(self.dp, "rt/joint_commands", msgs.JointState),
            qos=dds.reliable_qos(),
        )
        self.graph = dds.GraphAnnouncer(self.dp, name)
        self.graph.announce([self.js.reader], [self.cmd])
        self.graph_reader = dds.Reader(
            self.dp,
            Topic(self.dp, "ros_discovery_info", msgs.ParticipantEntitiesInfo),
            dds.discovery_qos(depth=50),
        )
        self.nodes: set[str] = set()

    def poll_graph(self) -> set[str]:
        for info in self.graph_reader.take(0.0):
            for n in info.node_entities_info_seq:
                self.nodes.add(n.node_namespace.rstrip("/") + "/" + n.node_name)
        return self.nodes

    def send(self, stamp: Any, names: list[str], positions: list[float], **kw: Any) -> None:
        m = self.msgs
        self.cmd.write(
            m.JointState(header=m.Header(stamp=stamp), name=names, position=positions, **kw)
        )

    def serve(self, policy: Any, bridge: Bridge, max_wall: float = 60.0) -> dict[int, Any]:
        """Answer each new /joint_states stamp with policy(t_ns, msg) until exit."""
        seen: dict[int, Any] = {}
        end = time.monotonic() + max_wall
        while bridge.proc.poll() is None and time.monotonic() < end:
            for js in self.js.take(0.05):
                t = self.msgs.ns_from_time(js.header.stamp)
                if t in seen:
                    continue  # republished sample
                seen[t] = js
                cmd = policy(t, js)
                if cmd is not None:
                    self.send(js.header.stamp, *cmd[:2], **(cmd[2] if len(cmd) > 2 else {}))
        return seen


def _default_pose() -> dict[str, float]:
    from sim_bridge.sim import Sim

    s = Sim()
    return dict(zip(s.joint_names, s.default_pose.tolist(), strict=True))


def _agree_command(t_ns: int, default: dict[str, float]) -> tuple | None:
    """The command for the tick at t_ns: shuffled partial targets, some bad ones."""
    k = round(t_ns / 20_000_000)
    rng = random.Random(k)
    names = list(default)
    if k % 17 == 5:
        return (["leg_left_1_joint", "arm_left_1_joint"], [0.0, 0.0])  # unknown joint
    if k % 19 == 7:
        return (["leg_left_1_joint", "leg_left_2_joint"], [0.0, math.nan])  # NaN
    if k % 23 == 11:
        return (["leg_left_1_joint", "leg_left_2_joint"], [0.0])  # wrong length
    if k % 29 == 13:
        return (["leg_left_1_joint"], [0.0], {"velocity": [0.0, 1.0]})  # wrong length
    chosen = rng.sample(names, rng.randint(1, 6))
    targets = {n: default[n] + 0.05 * math.sin(0.3 * k + i) for i, n in enumerate(chosen)}
    if k >= 40:  # a flat-footed squat by name from tick 40 on: knees +0.15, hip/ankle -0.075
        for side in ("left", "right"):
            for j, dq in ((3, -0.075), (4, 0.15), (5, -0.075)):
                targets[f"leg_{side}_{j}_joint"] = default[f"leg_{side}_{j}_joint"] + dq
    order = list(targets)
    rng.shuffle(order)
    return (order, [targets[n] for n in order])


def inner_lockstep_agrees_with_local_sim() -> None:
    """Lockstep: published data equal MuJoCo's; shuffled/partial/bad commands."""
    _assert_netns()
    import numpy as np
    from sim_bridge.sim import CommandRejected, Sim

    default = _default_pose()
    node = Node()
    ticks = 100
    # the Python stand-in node can pause past the default 0.5 s on a loaded machine; timeouts
    # have their own test (inner_lockstep_timeout_without_node)
    bridge = Bridge(
        "--lockstep",
        "--ticks",
        str(ticks),
        "--seed",
        "3",
        "--wait-for-peer",
        "30",
        "--lockstep-timeout",
        "5",
    )
    got = node.serve(lambda t, js: _agree_command(t, default), bridge)
    nodes_seen = node.poll_graph()
    stats, log = bridge.wait()
    assert sorted(got) == [k * 20_000_000 for k in range(ticks)], "one sample per tick, in order"

    sent_bad = {"unknown_joint": 0, "non_finite": 0, "length_mismatch": 0}
    sim = Sim()
    sim.reset(seed=3)
    for k in range(ticks):
        t = k * 20_000_000
        snap = sim.read_sensors()
        js = got[t]
        assert js.name == list(sim.joint_names)
        assert js.position == snap.joints.position.tolist(), f"tick {k}"
        assert js.velocity == snap.joints.velocity.tolist()
        assert js.effort == snap.joints.effort.tolist()
        cmd = _agree_command(t, default)
        assert cmd is not None
        try:
            sim.set_targets_by_name(
                cmd[0],
                cmd[1],
                **({"velocities": cmd[2]["velocity"]} if len(cmd) > 2 else {}),
            )
        except CommandRejected as e:
            sent_bad[e.reason] += 1
        sim.step_control_period()
    assert all(v > 0 for v in sent_bad.values()), sent_bad

    # the bridge counted exactly what we sent, warned, and never timed out
    assert stats["ticks"] == ticks, stats
    assert stats["lockstep_timeouts"] == 0, stats
    assert stats["commands_rejected"] == sent_bad, stats
    assert stats["commands_accepted"] == ticks - sum(sent_bad.values())
    assert "rejected /joint_commands: unknown_joint" in log
    assert "rejected /joint_commands: non_finite" in log
    assert "rejected /joint_commands: length_mismatch" in log

    # the knees went where they were sent, by name; the hip yaws stayed at their targets
    last = got[(ticks - 1) * 20_000_000]
    pos = dict(zip(last.name, last.position, strict=True))
    for side in ("left", "right"):  # (plus the servo's droop under the extra load)
        knee = f"leg_{side}_4_joint"
        assert 0.1 < pos[knee] - default[knee] < 0.23, (knee, pos[knee])
    # IMU / ground truth / wrenches / clock for the same stamps agree with MuJoCo
    imu = {node.msgs.ns_from_time(m.header.stamp): m for m in node.imu.take(0.5, 1000)}
    gt = {node.msgs.ns_from_time(m.header.stamp): m for m in node.gt.take(0.1, 1000)}
    lft = {node.msgs.ns_from_time(m.header.stamp): m for m in node.lft.take(0.1, 1000)}
    rft = {node.msgs.ns_from_time(m.header.stamp): m for m in node.rft.take(0.1, 1000)}
    clk = [node.msgs.ns_from_time(m.clock) for m in node.clock.take(0.1, 1000)]
    assert len(imu) > ticks * 0.9
    assert len(gt) > ticks * 0.9
    # /clock is reliable with depth 1 (a reader that lags gets the newest time, not a backlog),
    # so a loaded reader may miss one; every stamp it got is a tick's
    assert set(clk) <= set(got)
    assert len(set(clk)) > ticks * 0.9
    sim.reset(seed=3)
    for k in range(ticks):
        t = k * 20_000_000
        s = sim.read_sensors()
        if t in imu:
            o, w, a = (
                imu[t].orientation,
                imu[t].angular_velocity,
                imu[t].linear_acceleration,
            )
            assert imu[t].header.frame_id == "base_link"
            assert [o.w, o.x, o.y, o.z] == s.imu.orientation_wxyz.tolist()
            assert [w.x, w.y, w.z] == s.imu.angular_velocity.tolist()
            assert [a.x, a.y, a.z] == s.imu.linear_acceleration.tolist()
        if t in gt:
            p = gt[t].pose.pose.position
            assert [p.x, p.y, p.z] == s.ground_truth.position.tolist()
        if t in lft and t in rft:
            assert lft[t].header.frame_id == "left_sole_link"
            f = lft[t].wrench.force
            assert [f.x, f.y, f.z] == s.left_foot.force.tolist()
        cmd = _agree_command(t, default)
        with contextlib.suppress(CommandRejected):
            sim.set_targets_by_name(
                cmd[0],
                cmd[1],
                **({"velocities": cmd[2]["velocity"]} if len(cmd) > 2 else {}),
            )
        sim.step_control_period()
    # standing, the soles carry the weight, +z up (mean over the jiggling commands)
    both = [t for t in lft if t >= 500_000_000 and t in rft]
    fz = float(np.mean([lft[t].wrench.force.z + rft[t].wrench.force.z for t in both]))
    assert fz == pytest.approx(sim.total_mass * 9.81, rel=0.05), fz
    assert "/sim_bridge" in nodes_seen, nodes_seen  # announced in the ROS graph
    print("ok", stats["commands_accepted"], sent_bad)


def _reactive(default: dict[str, float]) -> Any:
    def policy(t_ns: int, js: Any) -> tuple:
        pos = dict(zip(js.name, js.position, strict=True))
        names = ["leg_right_4_joint", "leg_left_4_joint", "leg_left_3_joint"]
        k = t_ns / 20_000_000
        tg = [default[n] + 0.1 * math.sin(0.2 * k) - 0.5 * (pos[n] - default[n]) for n in names]
        return (names, tg)

    return policy


def inner_lockstep_is_deterministic() -> None:
    """Two lockstep runs, same seed (noise, drops, latency, push): same trajectory."""
    _assert_netns()
    default = _default_pose()
    node = Node()
    args = [
        "--lockstep",
        "--ticks",
        "80",
        "--wait-for-peer",
        "30",
        "--lockstep-timeout",
        "5",
        "--gyro-noise",
        "0.01",
        "--joint-pos-noise",
        "0.002",
        "--joint-vel-noise",
        "0.01",
        "--drop-commands",
        "0.1",
        "--command-latency",
        "0.01",
        "--push",
        "0.5:0.2:80,40,0",
    ]

    def run(seed: int) -> list[tuple]:
        b = Bridge(*args, "--seed", str(seed))
        got = node.serve(_reactive(default), b)
        stats, _ = b.wait()
        assert stats["lockstep_timeouts"] == 0, stats
        assert stats["commands_dropped"] > 0, stats
        time.sleep(0.3)
        return [tuple(got[t].position) + tuple(got[t].velocity) for t in sorted(got)]

    a, b, c = run(11), run(11), run(12)
    assert len(a) == 80
    assert a == b, "same seed must give the same joint trajectory"
    assert a != c, "a different seed must change the noise"
    print("ok deterministic")


def inner_realtime_factor() -> None:
    """Real-time mode for 6 s with a node in the loop: real-time factor 1.0 +- 0.05."""
    _assert_netns()
    default = _default_pose()
    node = Node()
    b = Bridge("--duration", "6", "--seed", "1")
    arrivals: list[tuple[float, int]] = []
    answered = 0
    names = list(default)
    end = time.monotonic() + 30
    while b.proc.poll() is None and time.monotonic() < end:
        for js in node.js.take(0.02):
            node.send(js.header.stamp, names, [default[n] for n in names])
            answered += 1
        for c in node.clock.take(0.0):
            arrivals.append((time.perf_counter(), node.msgs.ns_from_time(c.clock)))
    stats, _log = b.wait()
    assert answered > 250, answered
    assert abs(stats["real_time_factor"] - 1.0) <= 0.05, stats
    # independently: sim time advanced with the wall clock as seen by a subscriber
    arrivals = [a for a in arrivals if a[1] >= 1_000_000_000]  # after start-up
    (w0, s0), (w1, s1) = arrivals[0], arrivals[-1]
    rtf = (s1 - s0) * 1e-9 / (w1 - w0)
    assert abs(rtf - 1.0) <= 0.05, rtf
    assert stats["commands_accepted"] >= answered - 5
    assert stats["command_age_ms_mean"] < 20.0, stats  # applied within a control period
    print(f"ok rtf bridge={stats['real_time_factor']:.4f} subscriber={rtf:.4f}", stats)


def inner_lockstep_timeout_without_node() -> None:
    """No node: the bridge diagnoses, times out each tick, holds the default pose."""
    _assert_netns()
    from sim_bridge import dds, msgs

    dds.configure_cyclone()
    from cyclonedds.topic import Topic

    dp = dds.make_participant(dds.domain_id_from_env())
    r = dds.Reader(dp, Topic(dp, "rt/joint_states", msgs.JointState), dds.sensor_qos(depth=100))
    video = Path(tempfile.mkdtemp()) / "run.mp4"
    # a writer on the command topic with the wrong type: must be named in the diagnosis
    from cyclonedds.pub import DataWriter

    wrong = DataWriter(
        dp,
        Topic(dp, "rt/joint_commands", msgs.Float64MultiArray),
        qos=dds.reliable_qos(),
    )
    b = Bridge(
        "--lockstep",
        "--ticks",
        "10",
        "--wait-for-peer",
        "0.5",
        "--lockstep-timeout",
        "0.05",
        "--lockstep-republish",
        "0",
        # exercise the tester options through the CLI too
        "--record",
        str(video),
        "--record-size",
        "160x120",
        "--friction",
        "0.8",
        "--push",
        "0.05:0.05:5,0,0",
        "--joint-offset",
        "leg_left_1_joint=0.001",
        "--acc-noise",
        "0.01",
    )
    samples = []
    while b.proc.poll() is None:
        samples += r.take(0.05)
    samples += r.take(0.2)
    stats, log = b.wait()
    assert stats["lockstep_timeouts"] == 10, stats
    assert stats["ticks"] == 10, stats
    assert "no matched writer on 'rt/joint_commands'" in log, log
    assert "has type 'std_msgs::msg::dds_::Float64MultiArray_'" in log, log
    del wrong
    assert "keeping previous targets" in log
    assert video.stat().st_size > 1000, "--record wrote a video"
    assert "recorded 5 frames" in log
    default = _default_pose()
    assert samples, "the bridge published while waiting"
    last = samples[-1]
    for n, p in zip(last.name, last.position, strict=True):
        assert abs(p - default[n]) < 0.06, n
    print("ok timeout")


def inner_refuses_non_loopback_config() -> None:
    _assert_netns()
    d = Path(tempfile.mkdtemp())
    cfg = d / "eth.xml"
    cfg.write_text(
        "<CycloneDDS><Domain><General><Interfaces><NetworkInterface name='eth0'/>"
        "</Interfaces></General></Domain></CycloneDDS>"
    )
    env = {**os.environ, "CYCLONEDDS_URI": cfg.as_uri()}
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    r = subprocess.run(
        [sys.executable, "-m", "sim_bridge.cli", "--ticks", "1"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=d,
        check=False,
    )
    assert r.returncode == 2, r.stdout + r.stderr
    assert "refusing to start" in r.stderr
    print("ok refused")


def inner_viewer_under_xvfb() -> None:
    """--viewer opens MuJoCo's passive viewer on a virtual display and steps."""
    _assert_netns()
    d = Path(tempfile.mkdtemp())
    r = subprocess.run(
        [
            "xvfb-run",
            "-a",
            "-s",
            "-screen 0 800x600x24",
            sys.executable,
            "-m",
            "sim_bridge.cli",
            "--viewer",
            "--duration",
            "1",
            "--stats-json",
            str(d / "s.json"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=d,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    stats = json.loads((d / "s.json").read_text())
    assert stats["ticks"] == 50, stats
    print("ok viewer")


# ======================================================================
# the tests (outside)


def test_lockstep_published_state_agrees_with_mujoco_and_commands_by_name():
    out = run_in_netns("inner_lockstep_agrees_with_local_sim", DOMAINS["agree"])
    assert "ok" in out


def test_lockstep_determinism_over_dds():
    assert "ok deterministic" in run_in_netns(
        "inner_lockstep_is_deterministic", DOMAINS["determinism"]
    )


def test_realtime_factor_over_dds():
    assert "ok rtf" in run_in_netns("inner_realtime_factor", DOMAINS["realtime"])


def test_lockstep_timeout_and_diagnosis_without_node():
    assert "ok timeout" in run_in_netns("inner_lockstep_timeout_without_node", DOMAINS["timeout"])


def test_bridge_refuses_non_loopback_dds_config():
    assert "ok refused" in run_in_netns("inner_refuses_non_loopback_config", DOMAINS["refuse"])


def test_viewer_runs_on_a_virtual_display():
    if shutil.which("xvfb-run") is None:
        pytest.skip("xvfb-run not installed (apt-get install xvfb)")
    assert "ok viewer" in run_in_netns("inner_viewer_under_xvfb", DOMAINS["viewer"])
