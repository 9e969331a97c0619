"""`sim_bridge --profile pal` over DDS (issue 17.5, the bridge's side), inside `unshare -n`.

A Python stand-in for the node answers each lockstep tick through PAL's two leg controllers
(`trajectory_msgs/JointTrajectory` on `/left_leg_controller/command` and
`/right_leg_controller/command`); the same targets sent as one `/joint_commands` JointState to
the default profile give the same joint states at every tick, bit for bit. The IMU comes on
`/base_imu` in `imu_link` (the base_link reading turned by the URDF mount rpy (π, 0, 0)), the
ankle wrenches in the sole frames, and a non-finite trajectory is refused like a JointState.
"""

from __future__ import annotations

import math
import time
from typing import Any

import test_bridge_dds as h

MODULE = "test_bridge_profile_dds"
TICKS = 60
DT_NS = 20_000_000
NAN_TICK = 30
LEFT, RIGHT = "/left_leg_controller/command", "/right_leg_controller/command"


def _targets(default: dict[str, float], k: int) -> dict[str, float]:
    """A slow flat-footed squat by name (knees +0.15, hip/ankle pitch -0.075)."""
    s = min(k, 40) / 40
    out = dict(default)
    for side in ("left", "right"):
        for j, dq in ((3, -0.075), (4, 0.15), (5, -0.075)):
            out[f"leg_{side}_{j}_joint"] += s * dq
    return out


def _run(profile: str) -> tuple[dict[int, Any], dict[int, Any], dict[str, Any], list[str]]:
    """One lockstep run; returns (joint_states, imu by stamp, bridge stats, remote topics)."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    dds.configure_cyclone()
    dp = dds.make_participant(dds.domain_id_from_env())
    imu_topic = "/base_imu" if profile == "pal" else "/imu/data"

    def rd(name: str, typ: type) -> dds.Reader:
        return dds.Reader(dp, Topic(dp, dds.dds_topic_name(name), typ), dds.sensor_qos(depth=1000))

    js_r = rd("/joint_states", msgs.JointState)
    imu_r = rd(imu_topic, msgs.Imu)
    ft_r = rd("/left_ankle_ft", msgs.WrenchStamped)

    def wr(name: str, typ: type) -> Any:
        return DataWriter(dp, Topic(dp, dds.dds_topic_name(name), typ), qos=dds.reliable_qos())

    if profile == "pal":
        writers = {LEFT: wr(LEFT, msgs.JointTrajectory), RIGHT: wr(RIGHT, msgs.JointTrajectory)}
    else:
        writers = {"": wr("/joint_commands", msgs.JointState)}
    default = h._default_pose()
    names = list(default)
    side = {LEFT: [n for n in names if "_left_" in n], RIGHT: [n for n in names if "_right_" in n]}
    bridge = h.Bridge(
        "--lockstep", "--ticks", str(TICKS), "--profile", profile, "--seed", "3",
        "--wait-for-peer", "30", "--no-rosout",
    )  # fmt: skip
    js: dict[int, Any] = {}
    imus: dict[int, Any] = {}
    topics: list[str] = []
    end = time.monotonic() + 120
    while bridge.proc.poll() is None and time.monotonic() < end:
        for m in imu_r.take(0.0):
            imus[msgs.ns_from_time(m.header.stamp)] = m
        for m in ft_r.take(0.0):
            assert m.header.frame_id == "left_sole_link", m.header
        for m in js_r.take(0.02):
            t = msgs.ns_from_time(m.header.stamp)
            if t in js:
                continue  # republished
            js[t] = m
            if not topics:
                topics = sorted({w.topic for w in dds.remote_writers(dp)})
            k = t // DT_NS
            tgt = _targets(default, k)
            if profile == "pal":
                for topic, joints in side.items():
                    pos = [tgt[j] for j in joints]
                    if k == NAN_TICK:  # left refused, right repeats its targets: all held
                        held = _targets(default, k - 1)
                        pos = [math.nan if topic == LEFT else held[j] for j in joints]
                    point = msgs.JointTrajectoryPoint(
                        positions=pos, time_from_start=msgs.Duration(nanosec=DT_NS)
                    )
                    writers[topic].write(
                        msgs.JointTrajectory(header=m.header, joint_names=joints, points=[point])
                    )
            else:
                pos = [tgt[j] for j in names]
                if k == NAN_TICK:  # refused whole: every target held
                    pos[2] = math.nan
                writers[""].write(msgs.JointState(header=m.header, name=names, position=pos))
    stats, log = bridge.wait(30)
    dds.delete_entities(dds.shutdown_order(dp, [js_r, imu_r, ft_r], list(writers.values())))
    return js, imus, stats, topics


def inner_pal_profile() -> None:
    h._assert_netns()
    pal_js, pal_imu, pal_stats, pal_topics = _run("pal")
    def_js, def_imu, def_stats, _ = _run("default")
    for s in (pal_stats, def_stats):
        assert s["ticks"] == TICKS, s
        assert s["lockstep_timeouts"] == 0, s
        assert s["commands_rejected"] == {"non_finite": 1}, s
    assert pal_stats["commands_accepted"] == 2 * TICKS - 1, pal_stats  # two legs a tick
    assert "rt/base_imu" in pal_topics and "rt/imu/data" not in pal_topics, pal_topics
    assert sorted(pal_js) == sorted(def_js) == [k * DT_NS for k in range(TICKS)]
    for t in def_js:  # the trajectory path is exact
        assert list(pal_js[t].position) == list(def_js[t].position), f"t={t}"
    assert pal_js[(TICKS - 1) * DT_NS].position != def_js[0].position  # the squat happened
    common = sorted(set(pal_imu) & set(def_imu))
    assert len(common) > TICKS // 2, len(common)
    for t in common:
        p, d = pal_imu[t], def_imu[t]
        assert p.header.frame_id == "imu_link" and d.header.frame_id == "base_link"
        # R_mount^T v = (x, -y, -z); cos(pi/2) is 6e-17 in floating point, hence the 1e-12
        for a, b in (
            (p.angular_velocity, d.angular_velocity),
            (p.linear_acceleration, d.linear_acceleration),
        ):
            assert max(abs(a.x - b.x), abs(a.y + b.y), abs(a.z + b.z)) < 1e-12, (a, b)
        q, r = p.orientation, d.orientation  # q_base ⊗ (0, 1, 0, 0): (w, x, y, z) -> (-x, w, z, -y)
        assert max(abs(q.w + r.x), abs(q.x - r.w), abs(q.y - r.z), abs(q.z + r.y)) < 1e-12
    print(f"ok pal profile: {TICKS} ticks identical through the trajectory controllers")


def test_pal_profile_trajectory_controllers_and_flipped_imu_over_dds():
    out = h.run_in_netns("inner_pal_profile", 88, 300, MODULE)
    assert "ok pal profile" in out
