"""PAL's interfaces end to end (issue 17), inside `unshare -n`.

The same lockstep walk (same seed, same /cmd_vel) twice: once with our default topics, once with
PAL's on both sides (`sim_bridge --profile pal`; the node given `config/reemc_pal.yaml` through
`--ros-args --params-file`). In the PAL run the IMU arrives on `/base_imu` in the flipped
`imu_link` frame and the node answers through `/left_leg_controller/command` and
`/right_leg_controller/command` besides `/joint_commands`. The joint targets must be identical
at every tick: the IMU mount transform, the remapping and the trajectory output are exact.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from reemc_tools import proctree

import _sil

MODULE = "test_pal_profile"
POLICY = _sil.TRAINED_POLICY
PAL_PARAMS = _sil.ROOT / "policy_node" / "config" / "reemc_pal.yaml"
TICKS = 200
DT_NS = 20_000_000
CMD = (0.4, 0.0, 0.2)
CONTROLLERS = ("/left_leg_controller/command", "/right_leg_controller/command")
# The PAL file stands up slowly and waits for `walk`; here both runs use the same fast start,
# and the same target rate limit (on in the PAL file, off by default). The same snap too: the
# bridge starts exactly at the default pose, where the default profile snaps (0.05 rad) and
# the PAL file's 0 ramps (issue 23: 0 always ramps; before, `<=` snapped there as well).
SAME_START = [
    "stand_ramp_s:=0.3",
    "stand_settle_s:=0.1",
    "stand_snap_rad:=0.05",
    "auto_walk:=true",
    "cmd_timeout_s:=1000",
    "target_rate_limit:=true",
]


def _node(pal: bool) -> tuple[_sil.NodeProc, Path]:
    log_path = Path(tempfile.mkdtemp(prefix="policy_node_pal_")) / "node.log"
    ros = ["--ros-args"]
    if pal:
        # the MJCF the contract names (mjcf_path: contract): the IMU mount check runs on
        # PAL's frame as on a REEM-C
        ros += ["--params-file", str(PAL_PARAMS)]
        # no e-stop relay speaks on this graph but the test's own writer, and only on a
        # change: its heartbeat is off here (test_safety_dds checks it)
        ros += ["-p", "estop_timeout_s:=0"]
    for p in SAME_START:
        ros += ["-p", p]
    # ROS_DISTRO and RUST_LOG set; SIGTERM, 10 s, then its tree
    node = _sil.NodeProc(POLICY, "lockstep", ros_args=ros, log_path=log_path, cwd=_sil.ROOT)
    return node, log_path


def _run(pal: bool) -> tuple[dict[int, dict[str, float]], dict[str, dict[int, Any]], str]:
    """One lockstep walk; returns /joint_commands by stamp (name -> target), the trajectories
    by controller and stamp, and the node's log."""
    from cyclonedds.topic import Topic
    from sim_bridge import dds, msgs

    obs = _sil.Observer()
    traj = {
        t: dds.Reader(
            obs.dp,
            Topic(obs.dp, dds.dds_topic_name(t), msgs.JointTrajectory),
            dds.reliable_qos(100_000),
        )  # fmt: skip
        for t in CONTROLLERS
    }
    got_traj: dict[str, dict[int, Any]] = {t: {} for t in CONTROLLERS}
    obs.twist(*CMD)
    args = ["--lockstep", "--ticks", str(TICKS), "--seed", "5", "--wait-for-peer", "30"]
    bridge = _sil.Bridge(*args, "--policy", str(POLICY), *(["--profile", "pal"] if pal else []))
    node, log_path = _node(pal)

    def take() -> None:
        for t, r in traj.items():
            for m in r.take(0.0, max_samples=1024):
                got_traj[t][msgs.ns_from_time(m.header.stamp)] = m

    try:
        while bridge.proc.poll() is None:
            obs.twist(*CMD)
            obs.poll(0.01)
            take()
        stats, blog = bridge.wait()
        obs.drain(0.5)
        take()
    finally:
        node.stop()
    log = log_path.read_text()
    assert stats["ticks"] == TICKS, stats
    assert stats["lockstep_timeouts"] == 0, (stats, log[-2000:])
    assert stats["commands_rejected"] == {}, (stats, blog[-2000:])
    cmds = {
        msgs.ns_from_time(m.header.stamp): dict(zip(m.name, m.position, strict=True))
        for m in obs.got["cmds"]
    }
    assert "WALKING" in obs.modes(), (obs.transitions(), log[-2000:])
    rate = obs.got["state"][-1].get("target_rate")
    print(f"{'pal' if pal else 'default'}: target rate limit {rate}")
    return cmds, got_traj, log


def inner_default_and_pal_profiles_give_identical_targets() -> None:
    _sil.assert_netns()
    a, traj_a, _ = _run(pal=False)
    b, traj_b, log_b = _run(pal=True)
    ticks = [k * DT_NS for k in range(TICKS)]
    assert sorted(a) == ticks, "default: every tick answered once"
    assert sorted(b) == ticks, "pal: every tick answered once"
    assert not any(traj_a.values()), "no trajectories without controllers"
    assert "/base_imu" in log_b and "left_leg_controller" in log_b, log_b[-3000:]
    # PAL's flipped imu_link frame, configured as the file says, passes the node's own check
    assert "IMU mount check: configured imu_mount agrees" in log_b, log_b[-3000:]
    for t in ticks:
        assert a[t] == b[t], f"targets differ at t={t} ns:\n{a[t]}\n{b[t]}"
    # The trajectories carry the same targets, by name, one point one period ahead.
    for topic, side in zip(CONTROLLERS, ("_left_", "_right_"), strict=True):
        assert sorted(traj_b[topic]) == ticks, f"{topic}: every tick"
        for t, m in traj_b[topic].items():
            assert len(m.points) == 1
            p = m.points[0]
            assert (p.time_from_start.sec, p.time_from_start.nanosec) == (0, DT_NS)
            assert all(side in n for n in m.joint_names) and len(m.joint_names) == 6
            for n, v in zip(m.joint_names, p.positions, strict=True):
                assert v == b[t][n], (topic, t, n)
    print(f"ok pal profile: {TICKS} ticks, identical targets, trajectories on {CONTROLLERS}")


def inner_estop_over_dds() -> None:
    """std_msgs/Bool true on the PAL profile's e-stop topic damps the walking node, latched:
    a reset is refused while it stays true, accepted once released; a malformed Bool is
    refused and counted."""
    _sil.assert_netns()
    from dataclasses import dataclass

    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import IdlStruct, types
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from reemc_tools.bag import BagWriter, Recorder, read_bag
    from reemc_tools.topics import KNOWN_TOPICS
    from sim_bridge import dds
    from sim_bridge.msgs import Bool

    obs = _sil.Observer()
    estop = DataWriter(
        obs.dp, Topic(obs.dp, dds.dds_topic_name("/policy/estop"), Bool), qos=dds.reliable_qos(10)
    )
    obs.twist(*CMD)
    # more ticks than the test needs: it stops the bridge itself
    args = ["--lockstep", "--ticks", "100000", "--seed", "5", "--wait-for-peer", "30"]
    bridge = _sil.Bridge(*args, "--policy", str(POLICY), "--profile", "pal")
    node, log_path = _node(pal=True)

    def states() -> list[dict[str, Any]]:
        return obs.got["state"]

    # A look-alike writing the byte 2, which is no CDR bool: refused and counted, like any
    # undecodable message; the e-stop state stays as it was.
    @dataclass
    class BadBool(IdlStruct, typename="std_msgs::msg::dds_::Bool_"):
        __annotations__ = {"data": types.uint8}
        data = 0

    odd = DomainParticipant(dds.domain_id_from_env())
    bad = DataWriter(
        odd, Topic(odd, dds.dds_topic_name("/policy/estop"), BadBool), qos=dds.reliable_qos(10)
    )
    try:
        obs.wait_mode("WALKING", 60.0, tick=lambda: obs.twist(*CMD))
        bad.write(BadBool(data=2))
        end = time.monotonic() + 10.0
        while states()[-1]["counters"]["undecodable_msgs"] == 0:
            assert time.monotonic() < end, "a bool byte of 2 was not refused"
            obs.poll(0.05)
        assert states()[-1]["mode"] == "WALKING" and states()[-1]["estop"] is False
        # from here the e-stop input is recorded like any topic (DEPLOYING.md's record line)
        bag_dir = Path(tempfile.mkdtemp(prefix="estop_bag_")) / "bag"
        rec = Recorder(obs.dp, BagWriter(bag_dir), [KNOWN_TOPICS["/policy/estop"]])
        assert rec.wait_matched(["/policy/estop"], 10.0), "the recorder saw no e-stop writer"
        estop.write(Bool(data=True))
        obs.wait_mode("DAMPING", 10.0)
        damp = [s for s in states() if s["mode"] == "DAMPING"][0]
        assert damp["last_transition"]["reason"]["kind"] == "emergency_stop", damp
        assert damp["estop"] is True
        obs.send_operator("reset")
        obs.drain(0.5, 3.0)
        assert states()[-1]["mode"] == "DAMPING", "reset refused while engaged"
        assert states()[-1]["last_transition"] == damp["last_transition"], "no transition"
        estop.write(Bool(data=False))
        # the release shows once the node has ticked on it: in lockstep that is the bridge's
        # pace, which a loaded machine slows (a fixed 2 s window saw no state with it yet)
        end = time.monotonic() + 10.0
        while states()[-1]["estop"] is not False:
            assert time.monotonic() < end, f"release not on /policy/state: {states()[-1]}"
            obs.poll(0.05)
        obs.drain(0.3, 2.0)
        assert states()[-1]["mode"] == "DAMPING", "released: still latched"
        assert states()[-1]["estop"] is False
        obs.send_operator("reset")
        # Accepted: the machine leaves DAMPING (DAMPING -> WAITING -> STANDING; the robot has
        # sat down meanwhile, so STANDING may damp again at once for the tilt).
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            obs.poll(0.05)
            t = states()[-1]["last_transition"]
            if t["at"] > damp["last_transition"]["at"] and t["from"] != "DAMPING":
                break
        else:
            raise AssertionError(f"reset after release not accepted: {obs.transitions()[-4:]}")
    finally:
        node.stop()
        proctree.stop(bridge.proc, timeout_s=10.0)
    rec.wait_idle(idle_s=0.2, max_s=3.0)
    rec.close()
    recorded = [m.decode().data for m in read_bag(bag_dir, ["/policy/estop"])]
    assert recorded == [True, False], recorded
    log = log_path.read_text()
    assert "emergency stop ENGAGED" in log, log[-2000:]
    assert "undecodable message on /policy/estop" in log, log[-2000:]
    assert "Reset refused: the emergency stop is engaged" in log, log[-2000:]
    print("ok estop over DDS: damped, reset refused while engaged, accepted after release")


def test_default_and_pal_profiles_give_identical_targets():
    out = _sil.run_in_netns(
        "inner_default_and_pal_profiles_give_identical_targets", 117, 400, MODULE
    )
    assert "ok pal profile" in out


def test_estop_over_dds_damps_and_latches():
    out = _sil.run_in_netns("inner_estop_over_dds", 118, 300, MODULE)
    assert "ok estop over DDS" in out
