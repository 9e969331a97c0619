"""policy_node over DDS against a Cyclone DDS peer (Python), inside a private network namespace.

The outer pytest test re-runs this file with `--inner` under `unshare -n` (loopback only, so no
packet can leave the host). The inner part starts the Rust node in lockstep mode, feeds it
JointState (names reordered, one extra joint) / Imu / Twist stamped for tick k, waits for the
/joint_commands stamped for tick k, and finally checks every published target, action and
observation against the library's output for the same inputs (`cargo run --example replay`),
then floods the node with bad messages and checks that it is still alive and still publishing.

Needs: root (for unshare), `cargo build -p policy_node --bins --examples` done (the test builds
them if missing), `pip install cyclonedds==11.0.1`, and weights/random_init.
Message types: the bridge's Cyclone twins in sim_bridge/sim_bridge/msgs.py.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import _sil

ROOT = Path(__file__).resolve().parent.parent
POLICY = ROOT / "weights" / "random_init"
TARGET = ROOT / "target" / "debug"
# the node's overrides (lockstep, POLICY); the offline replay takes the same but the last (the
# policy_dir is passed separately)
REPLAY_PARAMS = [
    "stand_ramp_s=0.1",
    "stand_settle_s=0.04",
    "cmd_timeout_s=1000",
    "sensor_timeout_s=0.5",
]
NODE_PARAMS = [*REPLAY_PARAMS, "publish_forward_commands=true"]
# the IMU mount check (on by default) holds the walk for its 0.5 s window: 60 ticks leave
# the library more than 20 of walking
N_TICKS = 60


def _run_inner(flag: str, domain: int) -> None:
    assert POLICY.joinpath("policy.json").exists(), f"missing exported policy {POLICY}"
    _sil.build_debug_node(examples=True)
    _sil.run_file_in_netns(__file__, flag, domain, timeout_s=180)


def test_node_against_cyclone_in_private_netns() -> None:
    """Lockstep: published targets equal the library's; flood of bad input."""
    _run_inner("--inner", 41)


def test_node_realtime_sim_time_operator_graph_rosout() -> None:
    """Real-time loop on /clock, operator walk/stop, ROS graph entry and /rosout."""
    _run_inner("--inner-realtime", 42)


# ---------------------------------------------------------------------------------------------
# inner part: runs inside the namespace


def inner() -> int:
    sys.path.insert(0, str(ROOT / "sim_bridge"))
    os.environ.setdefault(
        "CYCLONEDDS_URI", (ROOT / "sim_bridge" / "sim_bridge" / "cyclone-loopback.xml").as_uri()
    )
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    contract = json.loads((POLICY / "policy.json").read_text())
    names = [j["name"] for j in contract["joints"]]
    domain = int(os.environ["ROS_DOMAIN_ID"])

    node = _sil.debug_node(Path("/tmp/policy_node_dds_test.log"), POLICY, "lockstep", *NODE_PARAMS)
    try:
        dp = dds.make_participant(domain)

        def T(n: str, t: type) -> Topic:
            return Topic(dp, dds.dds_topic_name(n), t)

        w_js = DataWriter(dp, T("/joint_states", msgs.JointState), qos=dds.sensor_qos(depth=10))
        w_imu = DataWriter(dp, T("/imu/data", msgs.Imu), qos=dds.sensor_qos(depth=10))
        w_cmd = DataWriter(dp, T("/cmd_vel", msgs.Twist), qos=dds.reliable_qos())
        w_cmds = DataWriter(dp, T("/cmd_vel_stamped", msgs.TwistStamped), qos=dds.reliable_qos())
        r_cmd = dds.Reader(dp, T("/joint_commands", msgs.JointState), dds.reliable_qos(depth=100))
        r_fwd = dds.Reader(
            dp,
            T("/leg_position_controller/commands", msgs.Float64MultiArray),
            dds.reliable_qos(depth=100),
        )
        r_act = dds.Reader(
            dp, T("/policy/action", msgs.Float32MultiArray), dds.reliable_qos(depth=100)
        )
        r_obs = dds.Reader(
            dp, T("/policy/observation", msgs.Float32MultiArray), dds.reliable_qos(depth=100)
        )
        r_state = dds.Reader(dp, T("/policy/state", msgs.String), dds.reliable_qos(depth=100))

        # Robot-side message: leg joints in reverse order, plus an extra joint first.
        msg_names = ["torso_1_joint", *reversed(names)]
        cmd = [0.4, -0.1, 0.2]
        steps = []
        got: dict[tuple[int, int], list[float]] = {}
        answers: dict[tuple[int, int], int] = {}  # how often each stamp was answered
        fwd, acts, obss, states = [], [], [], []

        def drain() -> None:
            for s in r_cmd.take():
                assert list(s.name) == names, f"joint_commands names {s.name}"
                k = (s.header.stamp.sec, s.header.stamp.nanosec)
                assert got.setdefault(k, list(s.position)) == list(s.position), "answer changed"
                answers[k] = answers.get(k, 0) + 1
            fwd.extend(list(s.data) for s in r_fwd.take())
            acts.extend(list(s.data) for s in r_act.take())
            obss.extend(list(s.data) for s in r_obs.take())
            states.extend(json.loads(s.data) for s in r_state.take())

        # An answer that leaves before the node's /joint_commands writer has matched our reader
        # is lost (the node answers a re-sent tick again, below). Wait for the match (and a
        # little for the node's side of discovery) before the first tick.
        t0 = time.monotonic()
        while r_cmd.matched_writers() == 0:
            assert time.monotonic() - t0 < 30, "the node's /joint_commands writer never matched"
            assert node.poll() is None, "node exited"
            time.sleep(0.05)
        time.sleep(0.5)
        t_start = time.monotonic()
        for k in range(N_TICKS):
            ns = 1_000_000_000 + k * 20_000_000
            stamp = msgs.time_from_ns(ns)
            key = (stamp.sec, stamp.nanosec)
            pos = [0.0] + [0.02 * math.sin(0.3 * k + i) for i in range(12)][::-1]
            vel = [0.0] + [0.1 * math.cos(0.2 * k + i) for i in range(12)][::-1]
            pitch = 0.05 * math.sin(0.1 * k)
            q = [0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2)]
            gyro = [0.01, -0.02, 0.03 * math.cos(0.1 * k)]
            js = msgs.JointState(
                header=msgs.Header(stamp=stamp, frame_id=""),
                name=msg_names,
                position=pos,
                velocity=vel,
                effort=[],
            )
            imu = msgs.Imu(header=msgs.Header(stamp=stamp, frame_id="base_link"))
            imu.orientation = msgs.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3])
            imu.angular_velocity = msgs.Vector3(x=gyro[0], y=gyro[1], z=gyro[2])
            steps.append(
                {
                    "stamp": list(key),
                    "cmd": cmd if k == 0 else None,
                    "names": msg_names,
                    "position": pos,
                    "velocity": vel,
                    "orientation": q,
                    "gyro": gyro,
                }
            )
            # Discovery may take a while for the first tick: resend the same stamp until answered.
            deadline = time.monotonic() + (15.0 if k == 0 else 3.0)
            while key not in got:
                assert time.monotonic() < deadline, f"no /joint_commands for tick {k} stamp {key}"
                assert node.poll() is None, "node exited"
                w_cmd.write(
                    msgs.Twist(
                        linear=msgs.Vector3(x=cmd[0], y=cmd[1]), angular=msgs.Vector3(z=cmd[2])
                    )
                )
                if k == 0:
                    time.sleep(0.05)  # let the command arrive before the first sensors
                w_js.write(js)
                w_imu.write(imu)
                for _ in range(20):
                    drain()
                    if key in got:
                        break
                    time.sleep(0.005)
        print(f"{N_TICKS} lockstep ticks in {time.monotonic() - t_start:.2f} s")
        time.sleep(0.3)
        drain()

        # The last tick sent again (as the bridge republishes when no answer came back) is
        # answered again with the same targets (checked in drain), without a second tick.
        n_answers, ticks = answers[key], states[-1]["counters"]["ticks"]
        repeated = states[-1]["loop"]["repeated_answers"]
        w_js.write(js)
        w_imu.write(imu)
        t0 = time.monotonic()
        while answers[key] == n_answers or states[-1]["loop"]["repeated_answers"] == repeated:
            assert time.monotonic() - t0 < 5, "a re-sent tick was not answered again"
            time.sleep(0.02)
            drain()
        assert states[-1]["counters"]["ticks"] == ticks, "the controller ticked a re-sent stamp"

        # The library's output for the same inputs.
        rep = subprocess.run(
            [str(TARGET / "examples" / "replay")],
            input=json.dumps({"policy_dir": str(POLICY), "params": REPLAY_PARAMS, "steps": steps}),
            capture_output=True,
            text=True,
            check=True,
        )
        lib = [json.loads(line) for line in rep.stdout.splitlines()]
        assert len(lib) == N_TICKS
        modes = [x["mode"] for x in lib]
        assert "STANDING" in modes and "WALKING" in modes, modes
        walking = [x for x in lib if x["policy_ran"]]
        assert len(walking) >= 20, len(walking)
        worst = 0.0
        for x in lib:
            key = tuple(x["stamp"])
            assert x["targets"] is not None, x
            assert key in got, f"node published nothing for {key}"
            for a, b in zip(got[key], x["targets"], strict=True):
                worst = max(worst, abs(a - b))
        assert worst == 0.0, f"published targets differ from the library's by {worst}"
        # action/observation topics: one per policy tick, equal to the library's (f32 exact)
        assert len(acts) == len(walking) and len(obss) == len(walking), (
            len(acts),
            len(obss),
            len(walking),
        )
        for a, o, x in zip(acts, obss, walking, strict=True):
            assert max(abs(p - q) for p, q in zip(a, x["action"], strict=True)) == 0.0
            assert max(abs(p - q) for p, q in zip(o, x["observation"], strict=True)) == 0.0
        # the k = 0 observation: last action 0, clock (0, 1), command scaled by [2, 2, 0.25]
        o0 = walking[0]["observation"]
        assert o0[31:43] == [0.0] * 12 and o0[43:45] == [0.0, 1.0], o0
        # command rate-limited from zero: vx = min(0.4, 1.0 m/s² · 0.02 s), observed × 2
        assert abs(o0[4] - 2.0 * 0.02) < 1e-6, o0[4:7]
        assert len(fwd) == len(got), (len(fwd), len(got))
        assert any(s["mode"] == "WALKING" for s in states), states[-1:]
        print(
            f"targets match the library for {len(lib)} ticks (max |diff| {worst}), "
            f"{len(walking)} policy ticks, states seen {len(states)}"
        )

        # TwistStamped is timed by its stamp: one stamped from another clock (far ahead) and one
        # stamped before the command in use are refused, with the reason in the log.
        before = states[-1]["counters"]["rejected_cmd_msgs"]
        for ns in (10**18, 500_000_000):
            w_cmds.write(
                msgs.TwistStamped(
                    header=msgs.Header(stamp=msgs.time_from_ns(ns)),
                    twist=msgs.Twist(linear=msgs.Vector3(x=1.0)),
                )
            )
        # (in lockstep /policy/state goes out with ticks: the counters are checked after the flood)
        t0 = time.monotonic()
        reasons = ("ahead of the node's clock", "before the command in use")
        while not all(r in Path("/tmp/policy_node_dds_test.log").read_text() for r in reasons):
            assert time.monotonic() - t0 < 10, "TwistStamped refusals not logged"
            time.sleep(0.1)

        # Flood with bad input: NaN, missing joints, wrong lengths, zero quaternion.
        base = 2_000_000_000
        for i in range(600):
            st = msgs.time_from_ns(base + i * 1_000_000)
            bad = [
                msgs.JointState(
                    header=msgs.Header(stamp=st),
                    name=msg_names,
                    position=[math.nan] * 13,
                    velocity=[0.0] * 13,
                    effort=[],
                ),
                msgs.JointState(
                    header=msgs.Header(stamp=st),
                    name=msg_names[:5],
                    position=[0.0] * 5,
                    velocity=[0.0] * 5,
                    effort=[],
                ),
                msgs.JointState(
                    header=msgs.Header(stamp=st),
                    name=msg_names,
                    position=[0.0] * 3,
                    velocity=[],
                    effort=[],
                ),
            ][i % 3]
            w_js.write(bad)
            imu = msgs.Imu(header=msgs.Header(stamp=st))
            imu.orientation = msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=0.0)
            w_imu.write(imu)
        states.clear()
        time.sleep(1.0)
        drain()
        assert node.poll() is None, "node died under a flood of bad messages"
        assert states, "no /policy/state after the flood"
        last = states[-1]
        assert last["counters"]["rejected_joint_msgs"] > 0, last
        assert last["counters"]["rejected_cmd_msgs"] == before + 2, last
        assert last["mode"] == "DAMPING", last
        assert last["last_transition"]["reason"]["kind"] == "invalid_input", last["last_transition"]
        print(
            f"after flood: node alive, mode {last['mode']}, "
            f"rejected js {last['counters']['rejected_joint_msgs']}"
        )
        print("INNER OK")
        return 0
    finally:
        node.stop()
        print("---- node log (tail) ----")
        print(Path("/tmp/policy_node_dds_test.log").read_text()[-3000:])


def inner_realtime() -> int:
    sys.path.insert(0, str(ROOT / "sim_bridge"))
    os.environ.setdefault(
        "CYCLONEDDS_URI", (ROOT / "sim_bridge" / "sim_bridge" / "cyclone-loopback.xml").as_uri()
    )
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    contract = json.loads((POLICY / "policy.json").read_text())
    names = [j["name"] for j in contract["joints"]]
    defaults = [j["default"] for j in contract["joints"]]
    domain = int(os.environ["ROS_DOMAIN_ID"])
    log_path = Path("/tmp/policy_node_dds_rt.log")
    node = _sil.debug_node(
        log_path,
        POLICY,
        "realtime",
        "stand_ramp_s=0.2",
        "stand_settle_s=0.0",
        "auto_walk=false",
        # a Python feeder can pause > 0.2 s on a loaded machine (staleness under sim
        # time has its own test: test_sim_in_loop's inner_stale_with_sim_time)
        "sensor_timeout_s=0.5",
        "state_rate_hz=20",
        flags=["--use-sim-time"],
    )
    try:
        dp = dds.make_participant(domain)

        def T(n: str, t: type) -> Topic:
            return Topic(dp, dds.dds_topic_name(n), t)

        w_clock = DataWriter(dp, Topic(dp, "rt/clock", msgs.Clock), qos=dds.sensor_qos())
        w_js = DataWriter(dp, T("/joint_states", msgs.JointState), qos=dds.sensor_qos())
        w_imu = DataWriter(dp, T("/imu/data", msgs.Imu), qos=dds.sensor_qos())
        w_op = DataWriter(dp, T("/policy/operator", msgs.String), qos=dds.reliable_qos(depth=10))
        r_cmd = dds.Reader(dp, T("/joint_commands", msgs.JointState), dds.sensor_qos(depth=200))
        r_state = dds.Reader(dp, T("/policy/state", msgs.String), dds.reliable_qos(depth=200))
        r_graph = dds.Reader(
            dp,
            Topic(dp, "ros_discovery_info", msgs.ParticipantEntitiesInfo),
            dds.discovery_qos(depth=50),
        )
        r_log = dds.Reader(dp, Topic(dp, "rt/rosout", msgs.Log), dds.rosout_qos())
        cmds, states, graph, logs = [], [], [], []

        def drain() -> None:
            cmds.extend((time.monotonic(), s) for s in r_cmd.take(max_samples=500))
            states.extend(json.loads(s.data) for s in r_state.take(max_samples=500))
            graph.extend(r_graph.take())
            logs.extend(r_log.take(max_samples=500))

        sim_ns = 5_000_000_000

        def run_for(seconds: float) -> None:
            nonlocal sim_ns
            t_end = time.monotonic() + seconds
            nxt = time.monotonic()
            while time.monotonic() < t_end:
                assert node.poll() is None, "node exited"
                sim_ns += 20_000_000
                st = msgs.time_from_ns(sim_ns)
                w_clock.write(msgs.Clock(clock=st))
                w_js.write(
                    msgs.JointState(
                        header=msgs.Header(stamp=st),
                        name=list(names),
                        position=list(defaults),
                        velocity=[0.0] * 12,
                        effort=[],
                    )
                )
                imu = msgs.Imu(header=msgs.Header(stamp=st, frame_id="base_link"))
                w_imu.write(imu)
                drain()
                nxt += 0.02
                time.sleep(max(0.0, nxt - time.monotonic()))

        # start-up and discovery take what a loaded machine gives them: measure the rate
        # only once the node stands, over a window that starts after that
        end = time.monotonic() + 20.0
        while not any(s["mode"] == "STANDING" for s in states):
            assert time.monotonic() < end, f"never STANDING: {states[-1:]}"
            run_for(0.1)
        run_for(2.5)
        assert not any(s["mode"] == "WALKING" for s in states), "walked without the operator"
        # /joint_commands at the contract period (50 Hz), stamped with sim time near ours
        recent = [c for c in cmds if c[0] > time.monotonic() - 2.0]
        rate = len(recent) / 2.0
        assert 40 <= rate <= 60, f"/joint_commands at {rate} Hz"
        last_stamp = msgs.ns_from_time(cmds[-1][1].header.stamp)
        assert abs(last_stamp - sim_ns) < 300_000_000, (last_stamp, sim_ns)
        assert list(cmds[-1][1].name) == names
        for p, d in zip(cmds[-1][1].position, defaults, strict=True):
            assert abs(p - d) < 1e-9, "standing at the default pose"

        w_op.write(msgs.String(data="walk"))
        run_for(1.0)
        assert any(s["mode"] == "WALKING" for s in states), states[-1:]
        w_op.write(msgs.String(data="stop"))
        run_for(0.5)
        last = states[-1]
        assert (
            last["mode"] == "DAMPING"
            and last["last_transition"]["reason"]["kind"] == "operator_stop"
        ), last
        overruns = last["loop"]["overruns"]
        print(
            f"realtime: {rate:.1f} Hz commands, overruns {overruns}, "
            f"skipped {last['loop']['skipped_ticks']}, "
            f"max tick {last['loop']['max_tick_us']} us"
        )

        # the node is in the ROS graph and logs to /rosout
        time.sleep(0.3)
        drain()
        nodes = {(n.node_namespace, n.node_name) for g in graph for n in g.node_entities_info_seq}
        assert ("/", "policy_node") in nodes, nodes
        texts = [m.msg for m in logs if m.name.endswith("policy_node")]
        assert any("STANDING → WALKING" in t for t in texts), texts[-5:]
        assert any(m.level == msgs.LOG_WARN and "DAMPING" in m.msg for m in logs), (
            "DAMPING logged at WARN"
        )
        print(f"graph nodes {sorted(nodes)}; {len(texts)} /rosout lines from the node")
        print("INNER OK")
        return 0
    finally:
        node.stop()
        print("---- node log (tail) ----")
        print(log_path.read_text()[-3000:])


if __name__ == "__main__" and "--inner" in sys.argv:
    sys.exit(inner())
if __name__ == "__main__" and "--inner-realtime" in sys.argv:
    sys.exit(inner_realtime())
