"""sim_bridge (Python, Cyclone) against policy_node (Rust, RustDDS), lockstep, netns.

Checks that the Rust node reads the bridge's messages correctly: every tick is answered
with a command stamped for it (no timeout, no rejection), the commands name the MJCF's
joints and stay inside their limits, and each observation the node publishes on
/policy/observation equals what the contract's segments give for the bridge's own
/joint_states and /imu/data of the same tick (matched through the joint-position
segment, float32 precision). Runs inside `unshare -n`.

Needs the node binary (built with cargo if missing) and weights/random_init.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
from reemc_tools import stack

import _sil
import test_bridge_dds as h

ROOT = Path(__file__).resolve().parent.parent
POLICY = ROOT / "weights" / "random_init"
NODE_BIN = ROOT / "target" / "debug" / "policy_node"
TICKS = 200


def _segments() -> dict[str, slice]:
    c = json.loads((POLICY / "policy.json").read_text())
    out, i = {}, 0
    for s in c["observation"]["segments"]:
        out[s["name"]] = slice(i, i + s["size"])
        i += s["size"]
    return out


def inner_bridge_with_rust_node() -> None:
    h._assert_netns()
    import numpy as np
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs
    from sim_bridge.sim import Sim

    sim = Sim()
    node = h.Node("test_observer")
    obs_r = dds.Reader(
        node.dp,
        Topic(node.dp, "rt/policy/observation", msgs.Float32MultiArray),
        dds.reliable_qos(2000),
    )
    cmd_r = dds.Reader(
        node.dp,
        Topic(node.dp, "rt/joint_commands", msgs.JointState),
        dds.reliable_qos(2000),
    )
    log_path = Path(tempfile.mkdtemp()) / "node.log"
    rust = _sil.NodeProc(  # ROS_DISTRO set, RUST_LOG as the caller's
        POLICY,
        "lockstep",
        "base_height_topic=/sim/ground_truth",
        "stand_ramp_s=0.5",
        binary=NODE_BIN,
        log_path=log_path,
        env=stack.child_env(rust_log=None),
    )
    try:
        bridge = h.Bridge("--lockstep", "--ticks", str(TICKS), "--wait-for-peer", "30")
        states: dict[int, msgs.JointState] = {}
        imus: dict[int, msgs.Imu] = {}
        obs: list[list[float]] = []
        cmds: list[msgs.JointState] = []
        while bridge.proc.poll() is None:
            for m in node.js.take(0.02):
                states[msgs.ns_from_time(m.header.stamp)] = m
            for m in node.imu.take(0.0):
                imus[msgs.ns_from_time(m.header.stamp)] = m
            obs += [list(o.data) for o in obs_r.take(0.0)]
            cmds += cmd_r.take(0.0)
        time.sleep(0.3)
        obs += [list(o.data) for o in obs_r.take(0.0)]
        cmds += cmd_r.take(0.0)
        stats, blog = bridge.wait()
    finally:
        rust.stop()  # SIGTERM, 10 s, then its tree
    node_log = log_path.read_text()
    assert stats["ticks"] == TICKS, stats
    assert stats["lockstep_timeouts"] == 0, (stats, node_log[-3000:])
    assert stats["commands_rejected"] == {}, (stats, blog[-3000:])
    assert stats["commands_accepted"] == TICKS, stats
    assert "WALKING" in node_log, node_log[-3000:]

    # commands: by name, the MJCF's joints, within limits, stamped with sensor stamps
    assert len(cmds) >= TICKS - 5
    for c in cmds:
        assert sorted(c.name) == sorted(sim.joint_names)
        for n, p in zip(c.name, c.position, strict=True):
            i = sim.joint_index[n]
            assert sim.joint_lower[i] - 1e-9 <= p <= sim.joint_upper[i] + 1e-9, (n, p)
        assert msgs.ns_from_time(c.header.stamp) in states

    # observations equal the contract's segments of the bridge's data for the same tick
    seg = _segments()
    default = sim.default_pose
    ticks = sorted(t for t in states if t in imus)
    table = np.array(
        [
            [dict(zip(states[t].name, states[t].position, strict=True))[n] for n in sim.joint_names]
            for t in ticks
        ]
    )
    matched = 0
    for raw in obs:
        o = np.asarray(raw)
        q = o[seg["joint_pos"]] + default
        k = int(np.argmin(np.abs(table - q).max(axis=1)))
        assert np.abs(table[k] - q).max() < 1e-5, "observation matches no published tick"
        t = ticks[k]
        js, imu = states[t], imus[t]
        vel = dict(zip(js.name, js.velocity, strict=True))
        np.testing.assert_allclose(
            o[seg["joint_vel"]], [vel[n] for n in sim.joint_names], atol=1e-4, rtol=1e-5
        )
        np.testing.assert_allclose(o[seg["yaw_rate"]], [0.25 * imu.angular_velocity.z], atol=1e-6)
        x, y, z, w = (
            imu.orientation.x,
            imu.orientation.y,
            imu.orientation.z,
            imu.orientation.w,
        )
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(o[seg["projected_gravity"]], R.T @ [0.0, 0.0, -1.0], atol=1e-6)
        matched += 1
    assert matched >= 50, matched
    print(f"ok rust node: {matched} observations matched, {len(cmds)} commands")


def test_bridge_with_rust_policy_node():
    if not (POLICY / "policy.json").exists():
        pytest.skip(f"no exported policy at {POLICY}")
    if not NODE_BIN.exists():
        if shutil.which("cargo") is None:
            pytest.skip("policy_node not built and no cargo")
        subprocess.run(["cargo", "build", "-p", "policy_node", "--bins"], cwd=ROOT, check=True)
    out = h.run_in_netns("inner_bridge_with_rust_node", 68, module="test_bridge_node")
    assert "ok rust node" in out
