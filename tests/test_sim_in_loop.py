"""Sim in the loop over DDS: sim_bridge (MuJoCo) + policy_node (Rust), each scenario inside its
own `unshare -n` namespace (loopback only) with its own ROS_DOMAIN_ID.

* determinism: same seed → the same /joint_commands stream twice (bit for bit); a bag of that
  run's sensors replayed into a fresh node reproduces the recorded actions and targets exactly;
* observation parity: every /policy/observation equals reemc_train.mdp.observation over
  robot_state_from_arrays of the bridge's MuJoCo state for the same tick (≤ 1e-4);
* faults: bridge killed mid-walk → DAMPING within the sensor timeout, bridge restarted + operator
  reset → STANDING → WALKING; /cmd_vel stale → command 0; NaN / reordered joint names;
* bag interop: a bag written by `rosbags` plays into the node.

These run with weights/random_init (the node's plumbing does not depend on the policy being any
good). The closed-loop walking checks live in test_walking.py (need the trained policy).
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

import _sil

# the random policy unless a test asks the inner process for another (REEMC_SIL_POLICY)
POLICY = Path(os.environ.get("REEMC_SIL_POLICY", _sil.RANDOM_POLICY))
DT_NS = 20_000_000
MODULE = "test_sim_in_loop"
FAST = ["stand_ramp_s=0.3", "stand_settle_s=0.1"]


def _contract() -> dict:
    return json.loads((POLICY / "policy.json").read_text())


def _lockstep_run(seed: int, ticks: int, cmd: tuple[float, float, float], bag: Path | None):
    """Bridge + node in lockstep with a constant /cmd_vel; returns the observer (and the bag)."""
    from reemc_tools.bag import BagWriter, Recorder
    from reemc_tools.topics import KNOWN_TOPICS

    obs = _sil.Observer()
    rec = None
    if bag is not None:
        names = ["/joint_states", "/imu/data", "/cmd_vel", "/joint_commands", "/policy/action"]
        rec = Recorder(obs.dp, BagWriter(bag), [KNOWN_TOPICS[n] for n in names])
    obs.twist(*cmd)
    bridge = _sil.Bridge(
        "--lockstep",
        "--ticks",
        str(ticks),
        "--seed",
        str(seed),
        "--wait-for-peer",
        "30",
        "--policy",
        str(POLICY),
    )
    node = _sil.NodeProc(
        POLICY, "lockstep", *FAST, "cmd_timeout_s=1000", "base_height_topic=/sim/ground_truth"
    )
    try:
        while bridge.proc.poll() is None:
            obs.twist(*cmd)
            obs.poll(0.01)
        stats, blog = bridge.wait()
        obs.drain(0.5)
    finally:
        node_log = node.stop()
        if rec is not None:
            rec.wait_idle(0.3)
            rec.close()
    assert stats["ticks"] == ticks, stats
    assert stats["lockstep_timeouts"] == 0, (stats, node_log[-2000:])
    assert stats["commands_accepted"] == ticks, (stats, blog[-2000:])
    return obs, stats, node_log


# ---------------------------------------------------------------------------------------------
# determinism + bag replay


def inner_determinism_and_bag_replay() -> None:
    _sil.assert_netns()
    from reemc_tools.bag import Player, read_bag, use_recorder_cyclone_config

    ticks = 250
    cmd = (0.4, -0.1, 0.3)
    tmp = Path(tempfile.mkdtemp())
    # this process records: the recorder's socket buffer, as `reemc-bag record` and preflight
    use_recorder_cyclone_config(tmp)
    bag = tmp / "run1"
    a, _, log_a = _lockstep_run(7, ticks, cmd, bag)
    b, _, _ = _lockstep_run(7, ticks, cmd, None)
    ca, cb = a.by_stamp("cmds"), b.by_stamp("cmds")
    assert sorted(ca) == [k * DT_NS for k in range(ticks)], "every tick answered once"
    assert sorted(ca) == sorted(cb)
    for t in ca:
        assert list(ca[t].position) == list(cb[t].position), f"run 2 differs at t={t} ns"
    assert "WALKING" in a.modes(), a.transitions()
    walking = [s for s in a.got["state"] if s["mode"] == "WALKING"]
    assert walking and max(abs(v) for v in walking[-1]["command"]) > 0, "command reached node"
    assert [list(x.data) for x in a.got["act"]] == [list(x.data) for x in b.got["act"]]
    n_act = len(a.got["act"])
    assert n_act > 150, n_act

    # replay the recorded sensors (+ /cmd_vel) into a fresh node, at a quarter of the speed
    msgs_ = list(read_bag(bag, ["/joint_states", "/imu/data", "/cmd_vel"]))
    recorded = [m.decode() for m in read_bag(bag, ["/joint_commands"])]
    rec_by_stamp = {a.msgs.ns_from_time(m.header.stamp): list(m.position) for m in recorded}
    rec_actions = [list(m.decode().data) for m in read_bag(bag, ["/policy/action"])]
    assert len(rec_by_stamp) == ticks, f"bag holds {len(rec_by_stamp)} of {ticks} commands"
    for topic in ("/joint_states", "/imu/data"):
        stamps = {a.msgs.ns_from_time(m.decode().header.stamp) for m in msgs_ if m.topic == topic}
        lost = sorted(set(rec_by_stamp) - stamps)
        assert not lost, f"recorder lost {len(lost)} of {ticks} {topic}, e.g. {lost[:5]}"
    assert rec_actions == [list(x.data) for x in a.got["act"]], "bag actions = live actions"

    c = _sil.Observer()
    node = _sil.NodeProc(POLICY, "lockstep", *FAST, "cmd_timeout_s=1000")
    try:
        player = Player(c.dp, msgs_, answer_topic="/joint_commands")
        assert player.wait_for_readers(15.0, ["/joint_states", "/imu/data"]), "node not found"
        time.sleep(0.5)
        player.play(rate=1.0)
        assert not player.unanswered, f"unanswered stamps {player.unanswered[:5]}"
        c.drain()
    finally:
        log_c = node.stop()
    got = c.by_stamp("cmds")
    missing = sorted(set(rec_by_stamp) - set(got))
    assert not missing, f"replayed node did not answer {len(missing)} stamps, e.g. {missing[:5]}"
    diff = [t for t in rec_by_stamp if list(got[t].position) != rec_by_stamp[t]]
    assert not diff, f"{len(diff)} targets differ from the recording, first t={diff[:3]}"
    assert [list(x.data) for x in c.got["act"]] == rec_actions, (
        f"actions differ: {len(c.got['act'])} vs {len(rec_actions)}\n{log_c[-1500:]}"
    )
    print(f"ok determinism: {ticks} ticks twice identical, {n_act} actions replayed exactly")
    del log_a


def test_same_seed_same_commands_and_bag_replay_reproduces_actions():
    out = _sil.run_in_netns("inner_determinism_and_bag_replay", 71, 300, MODULE)
    assert "ok determinism" in out


# ---------------------------------------------------------------------------------------------
# observation parity with the training code


def inner_observation_parity() -> None:
    _sil.assert_netns()
    import jax
    import mujoco
    from reemc_train import mdp
    from reemc_train.robot import load_robot
    from reemc_train.robot_state import (
        STATE_SPEC,
        StateLayout,
        robot_consts,
        robot_state_from_arrays,
    )
    from sim_bridge.sim import Sim

    jax.config.update("jax_platforms", "cpu")
    contract = _contract()
    ticks, seed, cmd = 200, 11, (0.6, 0.2, -0.4)
    o, _, node_log = _lockstep_run(seed, ticks, cmd, None)
    cmds = o.by_stamp("cmds")
    assert sorted(cmds) == [k * DT_NS for k in range(ticks)]
    walk = [t for t in o.transitions() if t["to"] == "WALKING"]
    assert len(walk) == 1, o.transitions()
    t_walk_ns = round(walk[0]["at"] * 1e9)
    policy_stamps = [t for t in sorted(cmds) if t >= t_walk_ns]
    observations = [np.asarray(x.data, dtype=np.float64) for x in o.got["obs"]]
    actions = [np.asarray(x.data, dtype=np.float64) for x in o.got["act"]]
    assert len(observations) == len(policy_stamps) == len(actions), (
        len(observations),
        len(policy_stamps),
        len(actions),
    )

    gc = contract["gait_clock"]
    cfg = mdp.EnvConfig(clock=mdp.GaitClock(gc["double_support_s"], gc["single_support_s"]))
    robot = load_robot()
    rc = robot_consts(robot, cfg)
    lay = StateLayout(robot)
    assert list(robot.joint_names) == [j["name"] for j in contract["joints"]]
    lower = np.array(contract["commands"]["lower"])
    upper = np.array(contract["commands"]["upper"])
    max_rate = np.array([1.0, 1.0, 2.0])  # the node's default cmd_max_rate
    dt = contract["control_period_s"]
    default = np.array([j["default"] for j in contract["joints"]])
    scale = np.array([j["action_scale"] for j in contract["joints"]])
    jl = np.array([j["lower"] for j in contract["joints"]])
    ju = np.array([j["upper"] for j in contract["joints"]])

    sim = Sim()
    sim.reset(seed=seed)
    js_live = o.by_stamp("js")
    command = np.zeros(3)
    last_action = np.zeros(12)
    k_walk = 0
    worst = 0.0
    obs_fn = jax.jit(lambda rs, ms: mdp.observation(cfg, rc, rs, ms, None))
    for k in range(ticks):
        t = k * DT_NS
        snap = sim.read_sensors()  # forward: sensordata consistent with qpos/qvel
        if t in js_live:  # the local replay is the bridge's physics, bit for bit
            assert list(js_live[t].position) == snap.joints.position.tolist(), f"tick {k}"
        if t >= t_walk_ns:
            i = k_walk
            target = np.clip(np.array(cmd), lower, upper)
            command = np.clip(
                command + np.clip(target - command, -max_rate * dt, max_rate * dt), lower, upper
            )
            state = np.zeros(lay.nstate)
            mujoco.mj_getState(sim.model, sim.data, state, STATE_SPEC)
            rs = robot_state_from_arrays(lay, state, np.asarray(sim.data.sensordata))
            # the observation reads command, tick and last_action; the other memory fields
            # (whatever the training code holds) are placeholders
            known = {
                "command": np.asarray(command, np.float32),
                "tick": np.int32(k_walk),
                "last_action": np.asarray(last_action, np.float32),
                "imu_quat": np.array([1.0, 0.0, 0.0, 0.0], np.float32),  # the nominal mount
                "noise_scale": np.float32(1.0),
            }
            ms = mdp.MdpState(**{f: known.get(f, np.int32(0)) for f in mdp.MdpState._fields})
            expect = np.asarray(obs_fn(rs, ms), dtype=np.float64)
            err = np.abs(expect - observations[i])
            worst = max(worst, float(err.max()))
            assert err.max() <= 1e-4, (
                f"policy tick {i} (sim tick {k}): max |node - training| = {err.max():.2e} at "
                f"index {int(err.argmax())}\nnode {observations[i]}\ntraining {expect}"
            )
            # the target the node sent follows the contract from its action
            tgt = np.clip(default + scale * actions[i], jl, ju)
            np.testing.assert_allclose(list(cmds[t].position), tgt, atol=1e-5)
            last_action = actions[i]
            k_walk += 1
        c = cmds[t]
        sim.set_targets_by_name(list(c.name), list(c.position))
        sim.step_control_period()
    assert k_walk == len(observations) > 100, k_walk
    print(f"ok parity ({POLICY.name}): {k_walk} policy ticks, max abs error {worst:.2e}")
    del node_log


def test_node_observation_equals_training_observation_every_tick():
    import reemc_train  # noqa: F401  (fails, never skips, without the training package)

    out = _sil.run_in_netns("inner_observation_parity", 72, 400, MODULE)
    assert "ok parity" in out
    print(out.strip().splitlines()[-1])


@pytest.mark.needs_trained_policy
def test_observation_parity_with_the_trained_policy(monkeypatch):
    """The same check while the trained policy walks (non-trivial gait clock, actions, states)."""
    if not (_sil.TRAINED_POLICY / "policy.json").exists():
        pytest.fail(f"NEEDS THE TRAINED POLICY: {_sil.TRAINED_POLICY} is missing", pytrace=False)
    monkeypatch.setenv("REEMC_SIL_POLICY", str(_sil.TRAINED_POLICY))
    out = _sil.run_in_netns("inner_observation_parity", 69, 400, MODULE)
    assert "ok parity" in out
    print(out.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------------
# faults in real time: bridge killed / restarted, /cmd_vel stale


SENSOR_TIMEOUT_S = 0.3
CMD_TIMEOUT_S = 0.5


def inner_realtime_faults() -> None:
    _sil.assert_netns()
    o = _sil.Observer()
    node = _sil.NodeProc(
        POLICY,
        "realtime",
        *FAST,
        f"sensor_timeout_s={SENSOR_TIMEOUT_S}",
        f"cmd_timeout_s={CMD_TIMEOUT_S}",
        "state_rate_hz=50",
    )
    bridges = []
    try:
        bridges.append(_sil.Bridge("--seed", "1", "--policy", str(POLICY)))

        def tw() -> None:
            o.twist(0.3, 0.0, 0.2)

        o.wait_mode("WALKING", 30.0, tick=tw)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            tw()
            o.poll(0.02)
        # 1. sensors stop: kill the bridge mid-walk
        t_kill = time.monotonic()
        bridges[0].proc.kill()
        t_damp = o.wait_mode("DAMPING", 5.0, tick=tw)
        latency = t_damp - t_kill
        tr = [t for t in o.transitions() if t["to"] == "DAMPING"][-1]
        assert tr["reason"]["kind"] in ("stale_joints", "stale_imu"), tr
        assert tr["reason"]["age_s"] <= SENSOR_TIMEOUT_S + 0.1, tr
        # the precise bound is `age_s` above (the node's clock); this one is what an observer
        # in another loaded process sees, so it only catches a node that never noticed
        assert latency <= SENSOR_TIMEOUT_S + 1.5, f"DAMPING {latency:.3f} s after the kill"
        # 2. DAMPING latches; the operator resets (→ WAITING: no sensors), then sensors resume
        #    from a restarted bridge → STANDING, and the operator's `walk` → WALKING (auto_walk
        #    acts on the first start-up only: a reset never starts motion by itself, issue 34).
        #    (Resuming sensors while DAMPING
        #    softens lets the robot sag and fall — the lockstep NaN test covers the latch with
        #    fresh sensors.)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            tw()
            o.poll(0.02)
        assert o.got["state"][-1]["mode"] == "DAMPING", "DAMPING latches"
        n = len(o.got["state"])
        o.send_operator("reset")
        o.wait_mode("WAITING", 5.0, tick=tw)
        bridges.append(_sil.Bridge("--seed", "2", "--policy", str(POLICY)))
        o.wait_mode("STANDING", 30.0, tick=tw)
        o.send_operator("walk")
        o.wait_mode("WALKING", 30.0, tick=tw)
        after = [s["mode"] for s in o.got["state"][n:]]
        seq = [m for i, m in enumerate(after) if i == 0 or after[i - 1] != m]
        assert seq == ["DAMPING", "WAITING", "STANDING", "WALKING"] or seq == [
            "WAITING",
            "STANDING",
            "WALKING",
        ], seq
        rs = [t for t in o.transitions() if t["reason"]["kind"] == "operator_reset"]
        assert rs, o.transitions()
        # 3. /cmd_vel stale: stop publishing; the command goes to zero (rate limited)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            tw()
            o.poll(0.02)
        assert abs(o.got["state"][-1]["command"][0] - 0.3) < 1e-6, o.got["state"][-1]
        t_stop = time.monotonic()
        while time.monotonic() < t_stop + CMD_TIMEOUT_S + 1.0:
            o.poll(0.02)
        last = o.got["state"][-1]
        assert last["mode"] == "WALKING", last
        assert last["command_stale"] is True, last
        assert last["command"] == [0.0, 0.0, 0.0], last
        print(f"ok faults: DAMPING {latency * 1e3:.0f} ms after the bridge died; {seq}")
    finally:
        log = node.stop()
        for b in bridges:
            if b.proc.poll() is None:
                b.proc.terminate()
                b.proc.wait(timeout=10)
    assert "DAMPING" in log


def test_realtime_faults_bridge_restart_and_stale_cmd_vel():
    out = _sil.run_in_netns("inner_realtime_faults", 73, 180, MODULE)
    assert "ok faults" in out
    print(out.strip().splitlines()[-1])


# ---------------------------------------------------------------------------------------------
# faults in lockstep with a scripted robot: names reordered every tick, NaN, recovery


def inner_nan_and_reordered_names() -> None:
    _sil.assert_netns()
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    contract = _contract()
    names = [j["name"] for j in contract["joints"]]
    default = {j["name"]: j["default"] for j in contract["joints"]}
    o = _sil.Observer()
    w_js = DataWriter(
        o.dp, Topic(o.dp, "rt/joint_states", msgs.JointState), qos=dds.sensor_qos(depth=10)
    )
    w_imu = DataWriter(o.dp, Topic(o.dp, "rt/imu/data", msgs.Imu), qos=dds.sensor_qos(depth=10))
    # synthetic sensors, not a robot whose IMU mount gravity could judge: the check is off
    node = _sil.NodeProc(
        POLICY,
        "lockstep",
        *FAST,
        "cmd_timeout_s=1000",
        "sensor_timeout_s=0.5",
        "imu_mount_check=off",
    )
    rng = random.Random(5)
    answered: dict[int, list[str]] = {}

    def tick(k: int, nan: bool = False, wait: float = 3.0) -> bool:
        stamp = msgs.time_from_ns(1_000_000_000 + k * DT_NS)
        order = names[:]
        rng.shuffle(order)
        pos = [default[n] + 0.01 * math.sin(k + i) for i, n in enumerate(order)]
        if nan:
            pos[3] = math.nan
        js = msgs.JointState(
            header=msgs.Header(stamp=stamp),
            name=order,
            position=pos,
            velocity=[0.0] * 12,
            effort=[],
        )
        imu = msgs.Imu(header=msgs.Header(stamp=stamp, frame_id="base_link"))
        imu.orientation = msgs.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
        key = msgs.ns_from_time(stamp)
        deadline = time.monotonic() + wait
        while key not in answered and time.monotonic() < deadline:
            w_js.write(js)
            w_imu.write(imu)
            o.poll(0.02)
            for c in o.got["cmds"]:
                answered.setdefault(msgs.ns_from_time(c.header.stamp), list(c.name))
        return key in answered

    try:
        o.twist(0.2, 0.0, 0.0)
        k = 0
        # Discovery: the node answers each stamp once, and its first answers can leave before
        # its /joint_commands writer has matched our reader (CI saw tick 0 go unanswered). Offer
        # new stamps, as the bridge does after its step timeout, until one is answered.
        t0 = time.monotonic()
        while not answered:
            tick(k, wait=1.0)
            k += 1
            assert time.monotonic() - t0 < 60, f"no answer in 60 s; node log:\n{node.log()[-3000:]}"
        while "WALKING" not in o.modes():
            assert tick(k), f"tick {k} not answered; node log:\n{node.log()[-3000:]}"
            k += 1
            assert k < 200, o.transitions()
        for _ in range(20):
            assert tick(k)
            k += 1
        assert all(v == names for v in answered.values()), "commands in contract order"
        # the joint_pos segment matches by name although the order changed every tick
        ob = np.asarray(o.got["obs"][-1].data)
        assert np.abs(ob[7:19]).max() < 0.011, ob[7:19]
        assert tick(k, nan=True), "NaN sample answered at once"
        k += 1
        o.poll(0.1)
        tr = o.transitions()[-1]
        assert tr["to"] == "DAMPING" and tr["reason"]["kind"] == "invalid_input", tr
        for _ in range(10):  # valid again: still DAMPING (latched)
            tick(k)
            k += 1
        o.poll(0.1)
        assert o.got["state"][-1]["mode"] == "DAMPING", o.got["state"][-1]
        o.send_operator("reset")
        time.sleep(0.2)
        n = len(o.transitions())
        # auto_walk acted on the first start-up only (issue 34): once STANDING, the operator
        # asks for the walk
        walk_sent = False
        while "WALKING" not in [t["to"] for t in o.transitions()[n - 1 :]]:
            assert tick(k), f"tick {k}"
            k += 1
            assert k < 400, o.transitions()
            if not walk_sent and o.got["state"][-1]["mode"] == "STANDING":
                o.send_operator("walk")
                walk_sent = True
        trs = o.transitions()[n - 1 :]
        seq = [(t["from"], t["to"]) for t in trs]
        # reset → WAITING → STANDING happen in one tick (/policy/state shows the last one)
        assert seq[-2:] == [("WAITING", "STANDING"), ("STANDING", "WALKING")], seq
        print(f"ok nan/reorder: {k} ticks, transitions {[t['to'] for t in o.transitions()]}")
    finally:
        node.stop()


def test_nan_in_sensors_and_reordered_joint_names():
    out = _sil.run_in_netns("inner_nan_and_reordered_names", 74, 180, MODULE)
    assert "ok nan/reorder" in out


# ---------------------------------------------------------------------------------------------
# bag interop: a bag written by rosbags plays into the node


def inner_rosbags_bag_plays_into_node() -> None:
    _sil.assert_netns()
    from reemc_tools.bag import Player, read_bag
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    contract = _contract()
    names = [j["name"] for j in contract["joints"]]
    default = [j["default"] for j in contract["joints"]]
    path = Path(tempfile.mkdtemp()) / "rosbags_bag"
    n_ticks = 60
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cj = w.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=ts)
        ci = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        cv = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=ts)
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        Hd, Tm = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
        t0 = 10**18
        tw = T["geometry_msgs/msg/Twist"](
            linear=V3(x=0.2, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0)
        )
        w.write(cv, t0, ts.serialize_cdr(tw, "geometry_msgs/msg/Twist"))
        for k in range(n_ticks):
            st_ns = 2_000_000_000 + k * DT_NS
            hdr = Hd(stamp=Tm(sec=st_ns // 10**9, nanosec=st_ns % 10**9), frame_id="")
            order = list(reversed(names))
            pos = np.array([default[names.index(n)] + 0.001 * k for n in order])
            js = T["sensor_msgs/msg/JointState"](
                header=hdr, name=order, position=pos, velocity=np.zeros(12), effort=np.zeros(0)
            )
            imu = T["sensor_msgs/msg/Imu"](
                header=hdr,
                orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=V3(x=0.0, y=0.0, z=0.01),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=V3(x=0.0, y=0.0, z=9.81),
                linear_acceleration_covariance=np.zeros(9),
            )
            t = t0 + 5_000_000 + k * 10_000_000  # 10 ms apart
            w.write(cj, t, ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))
            w.write(ci, t + 1000, ts.serialize_cdr(imu, "sensor_msgs/msg/Imu"))
            if k % 10 == 0:
                w.write(cv, t + 2000, ts.serialize_cdr(tw, "geometry_msgs/msg/Twist"))
    o = _sil.Observer()
    # a bag of synthetic sensors (level IMU, legs near the default): the mount check is off
    node = _sil.NodeProc(POLICY, "lockstep", *FAST, "cmd_timeout_s=1000", "imu_mount_check=off")
    try:
        p = Player(o.dp, list(read_bag(path)), answer_topic="/joint_commands")
        assert p.wait_for_readers(15.0, ["/joint_states", "/imu/data", "/cmd_vel"])
        time.sleep(0.5)
        p.play(rate=1.0)
        assert not p.unanswered, p.unanswered[:5]
        o.drain()
    finally:
        log = node.stop()
    got = o.by_stamp("cmds")
    want = [2_000_000_000 + k * DT_NS for k in range(n_ticks)]
    assert sorted(got) == want, (sorted(got)[:3], len(got), log[-1500:])
    assert "WALKING" in o.modes(), o.transitions()
    assert abs(o.got["state"][-1]["command"][0]) > 0, "the bag's /cmd_vel reached the node"
    ob = np.asarray(o.got["obs"][-1].data)
    np.testing.assert_allclose(ob[7:19], 0.001 * (n_ticks - 1), atol=1e-6)  # by name
    print(f"ok rosbags bag: {len(got)} ticks answered, {len(o.got['obs'])} policy ticks")


def test_bag_written_by_rosbags_plays_into_the_node():
    out = _sil.run_in_netns("inner_rosbags_bag_plays_into_node", 75, 180, MODULE)
    assert "ok rosbags bag" in out


# ---------------------------------------------------------------------------------------------
# the demo end to end (random policy, cut short): bag readable by rosbags, plot, summary


def test_demo_runs_and_writes_a_rosbags_readable_bag_and_plot(tmp_path):
    import os
    import subprocess

    if not _sil.h._netns_available():
        pytest.skip("needs `unshare -n`")
    out = tmp_path / "demo"
    env = dict(os.environ, ROS_DOMAIN_ID="76")
    r = subprocess.run(
        [
            "nice",
            "-n",
            "10",
            *_sil.demo_argv(out, POLICY),
            "--script",
            "stand:3:0,0,0;forward:2:1,0,0;turn:1:0,0,0.5",
        ],
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
        check=False,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "NOT TRAINED" in r.stdout  # loud about the random policy
    assert "private namespace (lo only)" in r.stdout
    s = json.loads((out / "summary.json").read_text())
    stats = json.loads((out / "bridge_stats.json").read_text())
    assert stats["ticks"] >= 300, stats  # the demo stops the bridge after the last tick
    assert stats["lockstep_timeouts"] == 0, stats
    counts = s["bag_message_counts"]
    for t in ("/joint_states", "/imu/data", "/sim/ground_truth", "/joint_commands", "/clock"):
        assert counts[t] >= 300, (t, counts)  # every tick (plus republished ones)
    assert [seg["name"] for seg in s["segments"]] == ["stand", "forward", "turn"]
    assert [t["to"] for t in s["transitions"]][:2] == ["STANDING", "WALKING"]
    png = (out / "tracking.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    from rosbags.highlevel import AnyReader

    with AnyReader([out / "bag"]) as rd:  # the bag's own embedded definitions
        conns = {c.topic: c for c in rd.connections}
        assert conns["/joint_states"].msgtype == "sensor_msgs/msg/JointState"
        n = 0
        for c, _t, raw in rd.messages(connections=[conns["/sim/ground_truth"]]):
            m = rd.deserialize(raw, c.msgtype)
            assert m.child_frame_id == "base_link"
            n += 1
        assert n == counts["/sim/ground_truth"]
    shutil.rmtree(out / "bag")


# ---------------------------------------------------------------------------------------------
# use_sim_time: a dead bridge stops /clock with the sensors; the node must still damp (this was
# a bug: controller time froze with /clock; fixed in policy_node 3108e5c)


def inner_stale_with_sim_time() -> None:
    _sil.assert_netns()
    o = _sil.Observer()
    node = _sil.NodeProc(
        POLICY,
        "realtime",
        *FAST,
        f"sensor_timeout_s={SENSOR_TIMEOUT_S}",
        "use_sim_time=true",
        "state_rate_hz=20",
    )
    b = _sil.Bridge("--seed", "1", "--policy", str(POLICY))
    try:
        o.wait_mode("WALKING", 30.0, tick=lambda: o.twist(0.2, 0.0, 0.0))
        b.proc.kill()  # the /clock source dies with the sensors
        try:
            o.wait_mode("DAMPING", 3.0)
        except AssertionError:
            last = o.got["state"][-1]
            raise AssertionError(
                f"still {last['mode']} 3 s after the bridge died: controller time froze at "
                f"{last['time_s']:.3f} s (use_sim_time), so sensors never look stale"
            ) from None
        print("ok stale with sim time")
    finally:
        node.stop()
        if b.proc.poll() is None:
            b.proc.kill()


def test_sensors_stop_with_sim_time_goes_to_damping():
    out = _sil.run_in_netns("inner_stale_with_sim_time", 70, 120, MODULE)
    assert "ok stale with sim time" in out


def test_demo_lockstep_is_deterministic(tmp_path):
    """Same seed, same script → the same /joint_commands stream, including the ticks where the
    scripted /cmd_vel changes (the demo relays the node's answers after publishing the next
    tick's command)."""
    import os
    import subprocess

    from reemc_tools.bag import read_bag
    from sim_bridge import msgs

    if not _sil.h._netns_available():
        pytest.skip("needs `unshare -n`")
    runs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        r = subprocess.run(
            [
                *_sil.demo_argv(out, POLICY),
                "--seed",
                "9",
                "--script",
                "stand:3:0,0,0;fwd:1.5:0.8,0,0.2;side:1:0,-0.3,0;quiet:1:none",
            ],
            capture_output=True,
            text=True,
            timeout=240,
            check=False,
            env=dict(os.environ, ROS_DOMAIN_ID=str(86 + i)),
        )
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        cmds = {
            msgs.ns_from_time(m.header.stamp): list(m.position)
            for m in (x.decode() for x in read_bag(out / "bag", ["/joint_commands"]))
        }
        states = [json.loads(x.decode().data) for x in read_bag(out / "bag", ["/policy/state"])]
        runs.append((cmds, states))
    (a, sa), (b, _) = runs
    assert sorted(a) == [k * DT_NS for k in range(len(a))] and len(a) == 325, len(a)
    assert a == b, f"{sum(a[t] != b.get(t) for t in a)} of {len(a)} ticks differ"
    # the command changed where the script says: the node's filtered command at 3.0 s + 1 tick
    walking = [s for s in sa if s["mode"] == "WALKING" and s["time_s"] > 3.0]
    assert walking and walking[0]["command"][0] > 0, walking[:1]
