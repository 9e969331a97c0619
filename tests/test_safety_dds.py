"""Issue 23: no motion the operator did not ask for since the last stop, no e-stop edge lost.

Four reproductions over DDS, each in its own `unshare -n`, against the node as an integrator
runs it on a REEM-C: `policy_node --params-file policy_node/config/reemc_pal.yaml` (real-time
loop, IMU on `/base_imu` in `imu_link`, JointTrajectory out, e-stop on `/policy/estop`,
`auto_walk: false`, `stand_snap_rad: 0.0`, rate limit on). The robot is a small Cyclone DDS
client here (`Robot`): it publishes the legs at the policy's default pose and an upright IMU
at 100 Hz, and reads `/policy/state`. No simulator: the node's decisions are the subject.

1. a `walk` sent in DAMPING (after `stop`, or while the e-stop is engaged) must not start
   walking after `reset`: only a `walk` after the latest reset does;
2. an e-stop pulse shorter than a control period damps (the edge latches);
3. `stand_snap_rad: 0` always ramps, even from a pose exactly at the default;
4. an e-stop flood is logged bounded (the first change, then a count), and counted in
   `/policy/state`.

Overrides, for a loaded 2-core runner only: `sensor_timeout_s=0.5` (a Python publisher may
pause longer than 0.1 s), and `stand_ramp_s=1.0` where the ramp's length is not the point.
`REEMC_POLICY_NODE` names another node binary (how the reproductions were run on the code
before the fix).
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
import time
from pathlib import Path
from typing import Any

import _sil

MODULE = "test_safety_dds"
POLICY = _sil.TRAINED_POLICY
PAL_PARAMS = _sil.ROOT / "policy_node" / "config" / "reemc_pal.yaml"
RATE_HZ = 100.0
ROBUST = ["sensor_timeout_s=0.5"]
SHORT_RAMP = [*ROBUST, "stand_ramp_s=1.0"]
SETTLE_S = 0.5  # config/policy_node.yaml's default; the PAL file keeps it


def _binary() -> Path:
    own = os.environ.get("REEMC_POLICY_NODE")
    return Path(own) if own else _sil.node_binary()


class Node(_sil.NodeProc):
    """policy_node on the PAL profile (its mode is the file's), its log in a temp file."""

    def __init__(self, *params: str) -> None:
        super().__init__(
            POLICY,
            None,
            *params,
            flags=["--params-file", str(PAL_PARAMS)],
            binary=_binary(),
            log_path=Path(tempfile.mkdtemp(prefix="policy_node_safety_")) / "node.log",
            cwd=_sil.ROOT,
        )


class Robot:
    """The robot's side of the PAL profile: legs at the default pose, an upright base whose IMU
    reports in `imu_link` (mounted rpy (pi, 0, 0)); the operator's and the e-stop's writers."""

    def __init__(self, imu_pitch_error_deg: float = 0.0, imu_frame: str = "imu_link") -> None:
        from cyclonedds.topic import Topic
        from sim_bridge import dds, msgs

        dds.configure_cyclone()
        self.msgs = msgs
        self.dp = dp = dds.make_participant(dds.domain_id_from_env())
        contract = json.loads((POLICY / "policy.json").read_text())
        self.names = [j["name"] for j in contract["joints"]]
        self.default = [float(j["default"]) for j in contract["joints"]]

        def topic(name: str, typ: type) -> Any:
            return Topic(dp, dds.dds_topic_name(name), typ)

        self.w_js = dds.make_writer(dp, topic("/joint_states", msgs.JointState), dds.sensor_qos())
        self.w_imu = dds.make_writer(dp, topic("/base_imu", msgs.Imu), dds.sensor_qos())
        self.w_op = dds.make_writer(
            dp, topic("/policy/operator", msgs.String), dds.reliable_qos(10)
        )
        self.w_estop = dds.make_writer(dp, topic("/policy/estop", msgs.Bool), dds.reliable_qos(10))
        self.r_state = dds.Reader(
            dp, topic("/policy/state", msgs.String), dds.reliable_qos(100_000)
        )  # fmt: skip
        self.states: list[dict[str, Any]] = []
        self._next = time.monotonic()
        # the e-stop relay: its level, sent with every sensor sample while `relay_alive` (the
        # PAL profile's `estop_timeout_s` damps without it)
        self.estop_level = False
        self.relay_alive = True
        # imu_link = base_link turned by pi about x, then (a mounting error) by this about y:
        # q = Rx(pi) * Ry(d) = (x cos(d/2), z sin(d/2)), w 0
        self.imu_frame = imu_frame
        half = math.radians(imu_pitch_error_deg) / 2.0
        self.imu_q = (math.cos(half), 0.0, math.sin(half), 0.0)  # x, y, z, w

    def publish_sensors(self) -> None:
        m = self.msgs
        stamp = m.time_from_ns(time.time_ns())
        self.w_js.write(
            m.JointState(
                header=m.Header(stamp=stamp),
                name=self.names,
                position=self.default,
                velocity=[0.0] * len(self.names),
                effort=[],
            )
        )
        # imu_link is base_link turned by pi about x: an upright base reads q = (1, 0, 0, 0)
        imu = m.Imu(header=m.Header(stamp=stamp, frame_id=self.imu_frame))
        x, y, z, w = self.imu_q
        imu.orientation = m.Quaternion(x=x, y=y, z=z, w=w)
        imu.linear_acceleration = m.Vector3(x=0.0, y=0.0, z=-9.81)
        self.w_imu.write(imu)
        if self.relay_alive:
            self.w_estop.write(m.Bool(data=self.estop_level))

    def pump(self, seconds: float) -> None:
        """Publish the sensors at RATE_HZ and collect /policy/state for `seconds`."""
        end = time.monotonic() + seconds
        while True:
            now = time.monotonic()
            if now >= self._next:
                self.publish_sensors()
                self._next = max(self._next + 1.0 / RATE_HZ, now)
            self.states += [json.loads(s.data) for s in self.r_state.take(0.0, 1024)]
            if now >= end:
                return
            time.sleep(max(0.0, min(self._next, end) - time.monotonic()))

    def operator(self, req: str) -> None:
        self.w_op.write(self.msgs.String(data=req))

    def estop(self, engaged: bool) -> None:
        self.estop_level = engaged
        self.w_estop.write(self.msgs.Bool(data=engaged))

    def wait_matched(self, timeout_s: float = 20.0) -> None:
        """Until the node reads our operator and e-stop writers (a request sent before that
        would be lost, and the test would prove nothing)."""
        end = time.monotonic() + timeout_s
        while True:
            ok = all(
                w.get_publication_matched_status().current_count > 0
                for w in (self.w_op, self.w_estop)
            )
            if ok:
                return
            assert time.monotonic() < end, "the node did not match the operator/e-stop writers"
            self.pump(0.05)

    def wait_mode(self, mode: str, timeout_s: float, since: int = 0) -> dict[str, Any]:
        """Pump until a /policy/state (from index `since`) reports `mode`; returns it."""
        end = time.monotonic() + timeout_s
        while True:
            for s in self.states[since:]:
                if s["mode"] == mode:
                    return s
            assert time.monotonic() < end, f"no {mode} in {timeout_s} s: {self.transitions()}"
            self.pump(0.02)

    def wait_released(self, timeout_s: float) -> None:
        """Pump until /policy/state shows the e-stop released."""
        end = time.monotonic() + timeout_s
        while not (self.states and self.states[-1]["estop"] is False):
            assert time.monotonic() < end, f"release not on /policy/state: {self.states[-1:]}"
            self.pump(0.02)

    def transitions(self) -> list[dict[str, Any]]:
        seen: list[dict[str, Any]] = []
        for s in self.states:
            t = s.get("last_transition")
            if t and t not in seen:
                seen.append(t)
        return seen

    def modes_since(self, since: int) -> set[str]:
        return {s["mode"] for s in self.states[since:]}


def _start(
    *params: str,
    imu_pitch_error_deg: float = 0.0,
    imu_frame: str = "imu_link",
) -> tuple[Node, Robot]:
    _sil.assert_netns()
    robot = Robot(imu_pitch_error_deg, imu_frame)
    robot.pump(0.2)
    node = Node(*params)
    robot.wait_matched()
    robot.wait_mode("STANDING", 30.0)
    return node, robot


def inner_walk_does_not_survive_a_stop() -> None:
    """Issue 23.1: a `walk` sent in DAMPING (after `stop`; while the e-stop is engaged) does
    not walk after `reset`; a `walk` after the reset does."""
    node, robot = _start(*SHORT_RAMP)
    log = ""
    try:
        for how in ("stop", "estop"):
            n = len(robot.states)
            if how == "stop":
                robot.operator("stop")
            else:
                robot.estop(True)
            robot.wait_mode("DAMPING", 5.0, n)
            robot.operator("walk")
            robot.pump(0.3)
            if how == "estop":
                robot.estop(False)
                # a reset drained with the release is judged first, as if still engaged
                # (refused): send it once the node shows the release
                robot.wait_released(5.0)
            n = len(robot.states)
            robot.operator("reset")
            # ramp 1.0 s + settle 0.5 s, and a margin
            robot.pump(1.0 + SETTLE_S + 1.0)
            modes = robot.modes_since(n)
            assert "WALKING" not in modes, (
                f"{how}: a walk sent in DAMPING walked after reset: {robot.transitions()[-4:]}"
            )
            assert robot.states[-1]["mode"] == "STANDING", robot.transitions()[-4:]
            print(f"{how}: walk in DAMPING refused; after reset the robot stands and waits")
        # a walk after the reset walks
        n = len(robot.states)
        robot.operator("walk")
        walking = robot.wait_mode("WALKING", 5.0, n)
        assert walking["last_transition"]["reason"]["kind"] == "operator_walk", walking
    finally:
        log = node.stop()
    refused = [ln for ln in log.splitlines() if "Walk refused" in ln]
    assert len(refused) == 2, log[-3000:]
    print(refused[0][-160:])
    print("ok walk does not survive a stop")


def inner_short_estop_pulse_damps() -> None:
    """Issue 23.2: `true` then `false` within one control period damps (latched), and only
    `reset` leaves DAMPING."""
    node, robot = _start(*SHORT_RAMP)
    try:
        n = len(robot.states)
        robot.estop(True)
        robot.estop(False)  # microseconds later: well inside one 20 ms period
        robot.pump(1.0)
        damped = [s for s in robot.states[n:] if s["mode"] == "DAMPING"]
        assert damped, f"an e-stop pulse was lost: {robot.transitions()[-3:]}"
        assert damped[0]["last_transition"]["reason"]["kind"] == "emergency_stop", damped[0]
        last = robot.states[-1]
        assert last["mode"] == "DAMPING" and last["estop"] is False, last
        counters = last["counters"]
        assert (counters["estop_engaged"], counters["estop_released"]) == (1, 1), counters
        # real time: damped at once, on the message, not at the next deadline: by a tick of
        # its own, or by the deadline's tick when the sample came in the drain just before it
        lp = last["loop"]
        assert lp["estop_ticks"] + lp["estop_deadline_ticks"] == 1, lp
        n = len(robot.states)
        robot.operator("reset")
        robot.wait_mode("STANDING", 5.0, n)
    finally:
        log = node.stop()
    assert "emergency stop ENGAGED" in log, log[-3000:]
    print("ok a short e-stop pulse damps")


def inner_snap_zero_always_ramps() -> None:
    """Issue 23.3: the PAL profile's `stand_snap_rad: 0.0` ramps over `stand_ramp_s` (4 s)
    even from a pose exactly at the default: a `walk` at once walks only after the ramp."""
    node, robot = _start(*ROBUST)
    try:
        standing = robot.states[-1]["last_transition"]
        assert standing["to"] == "STANDING", standing
        n = len(robot.states)
        robot.operator("walk")
        walking = robot.wait_mode("WALKING", 10.0, n)["last_transition"]
        ramp = walking["at"] - standing["at"]
        print(f"STANDING at {standing['at']:.3f} s, WALKING at {walking['at']:.3f} s")
        assert ramp >= 4.0 - 0.03, f"the 4 s ramp was skipped: walking {ramp:.3f} s after STANDING"
    finally:
        node.stop()
    print("ok stand_snap_rad 0 always ramps")


def inner_estop_flood_is_logged_bounded() -> None:
    """Issue 23.4: 1,000 alternating e-stop samples in about a second: a few log lines (the
    first change, then counts), every change counted on /policy/state, DAMPING latched."""
    node, robot = _start(*SHORT_RAMP)
    changes = 1000
    try:
        for i in range(changes):
            robot.estop(i % 2 == 0)  # ENGAGED first, released last
            if i % 10 == 9:
                robot.pump(0.01)
        robot.pump(2.0)  # past the log's burst window: the count is written out
    finally:
        log = node.stop()
    lines = [ln for ln in log.splitlines() if "emergency stop" in ln]
    print(f"{len(lines)} e-stop log lines for {changes} samples:")
    print("\n".join(ln[-150:] for ln in lines[:8]))
    assert 1 <= len(lines) <= 6, f"{len(lines)} e-stop log lines for {changes} changes"
    assert "emergency stop ENGAGED" in lines[0], lines[0]
    last = robot.states[-1]
    assert last["mode"] == "DAMPING" and last["estop"] is False, last
    c = last["counters"]
    seen = c["estop_engaged"] + c["estop_released"]
    # reliable, but a keep-last-10 reader may drop samples it had no room for
    assert seen >= changes // 2 and c["estop_engaged"] == c["estop_released"], c
    counted = sum(int(x) for x in re.findall(r"emergency stop: (\d+) more changes?", log))
    # a change logged on its own line starts a burst: the first, and any after a pause of
    # the flood longer than the burst window (a loaded machine can pause this process)
    alone = len(re.findall(r"emergency stop (?:ENGAGED|released)$", log, re.MULTILINE))
    assert counted + alone == seen, (
        f"{counted} changes in the summaries and {alone} alone, {seen} on /policy/state"
    )
    print(f"{seen} e-stop changes counted on /policy/state")
    print("ok e-stop flood logged bounded")


def inner_wrong_imu_mount_refuses_walk() -> None:
    """The PAL profile checks its IMU mount (`mjcf_path` set in the file): an IMU mounted 3 deg
    off what `reemc_pal.yaml` says is found at STANDING and every `walk` is refused (a robot
    standing upright; the legs at the default pose say so). Mounted as the file says, the
    check passes (the other reproductions here walk through it)."""
    node, robot = _start(*SHORT_RAMP, imu_pitch_error_deg=3.0)
    try:
        end = time.monotonic() + 10.0
        while not (robot.states and (robot.states[-1].get("imu_mount_check") or {}).get("result")):
            assert time.monotonic() < end, f"no IMU mount verdict: {robot.states[-1:]}"
            robot.pump(0.05)
        check = robot.states[-1]["imu_mount_check"]
        assert check["result"]["verdict"] == "fail", check
        assert 2.5 < check["result"]["error_deg"] < 3.5, check
        n = len(robot.states)
        robot.operator("walk")
        robot.pump(1.5)
        assert "WALKING" not in robot.modes_since(n), robot.transitions()[-3:]
        assert robot.states[-1]["mode"] == "STANDING", robot.transitions()[-3:]
        assert robot.states[-1]["counters"]["refused_requests"] >= 1, robot.states[-1]
    finally:
        log = node.stop()
    assert "IMU mount check FAILED" in log, log[-3000:]
    print(f"IMU mount 3 deg off: {check['result']}")
    print("ok wrong imu mount refuses walk")


# ---- start-up that fails closed (issue 34); each fails on the node before it ---------------


def inner_check_without_model_refuses_walk() -> None:
    """`imu_mount_check: check` with no robot model (`mjcf_path ""`) cannot run: `walk` is
    refused, by name, and STANDING never walks (it used to warn and walk)."""
    node, robot = _start(*SHORT_RAMP, 'mjcf_path=""')
    try:
        n = len(robot.states)
        robot.operator("walk")
        robot.pump(1.0 + SETTLE_S + 1.0)
        assert "WALKING" not in robot.modes_since(n), robot.transitions()[-3:]
        last = robot.states[-1]
        assert last["mode"] == "STANDING" and last["walk_refused"] == "mount_check_cannot_run", last
        assert last["counters"]["refused_requests"] >= 1, last
    finally:
        log = node.stop()
    assert "the IMU mount cannot be checked, so `walk` is refused" in log, log[-3000:]
    assert "Walk refused: the IMU mount check cannot run" in log, log[-3000:]
    print("ok a mount check that cannot run refuses walk")


def inner_wrong_imu_frame_refuses_walk() -> None:
    """The PAL profile's `imu_frame_id: imu_link`: an IMU that reports in `base_link` (PAL's
    hardware driver, with the simulation's mount configured) refuses `walk`; gravity alone
    cannot show it when the two frames differ by a yaw."""
    node, robot = _start(*SHORT_RAMP, imu_frame="base_link")
    try:
        n = len(robot.states)
        robot.operator("walk")
        robot.pump(1.0 + SETTLE_S + 1.0)
        assert "WALKING" not in robot.modes_since(n), robot.transitions()[-3:]
        last = robot.states[-1]
        assert last["walk_refused"] == "imu_frame", last
        assert (last["imu_frame"], last["imu_frame_seen"]) == ("imu_link", "base_link"), last
    finally:
        log = node.stop()
    assert "IMU frame check FAILED" in log, log[-3000:]
    print("ok a wrong IMU frame refuses walk")


def inner_auto_walk_only_on_the_first_start_up() -> None:
    """`auto_walk: true` walks by itself on the first start-up; after a `stop` and a `reset`
    the robot stands and waits for an operator `walk` (a reset never starts motion)."""
    node, robot = _start(*SHORT_RAMP, "auto_walk=true")
    try:
        first = robot.wait_mode("WALKING", 10.0)
        assert first["last_transition"]["reason"]["kind"] == "stand_complete", first
        n = len(robot.states)
        robot.operator("stop")
        robot.wait_mode("DAMPING", 5.0, n)
        n = len(robot.states)
        robot.operator("reset")
        robot.wait_mode("STANDING", 5.0, n)
        robot.pump(1.0 + SETTLE_S + 1.5)  # the whole ramp and settle, and a margin
        assert "WALKING" not in robot.modes_since(n), robot.transitions()[-3:]
        n = len(robot.states)
        robot.operator("walk")
        walking = robot.wait_mode("WALKING", 5.0, n)
        assert walking["last_transition"]["reason"]["kind"] == "operator_walk", walking
    finally:
        node.stop()
    print("ok auto_walk acts on the first start-up only")


def inner_silent_estop_relay_damps() -> None:
    """The PAL profile's `estop_timeout_s` (0.5 s): no relay yet, no STANDING; with it, the
    robot stands and walks; the relay going silent damps (reason stale_estop), latched: its
    return needs a `reset`."""
    _sil.assert_netns()
    robot = Robot()
    robot.relay_alive = False  # from before the node starts: it has never heard the relay
    robot.pump(0.2)
    node = Node(*SHORT_RAMP)
    try:
        robot.wait_matched()
        robot.pump(1.5)
        assert robot.states and all(s["mode"] == "WAITING" for s in robot.states), robot.states[-1:]
        robot.relay_alive = True
        robot.wait_mode("STANDING", 5.0)
        n = len(robot.states)
        robot.operator("walk")
        robot.wait_mode("WALKING", 5.0, n)
        n = len(robot.states)
        robot.relay_alive = False
        damp = robot.wait_mode("DAMPING", 3.0, n)
        reason = damp["last_transition"]["reason"]
        assert reason["kind"] == "stale_estop" and reason["age_s"] > 0.5, damp
        robot.relay_alive = True
        robot.pump(1.0)
        assert robot.states[-1]["mode"] == "DAMPING", "latched"
        n = len(robot.states)
        robot.operator("reset")
        robot.wait_mode("STANDING", 5.0, n)
    finally:
        log = node.stop()
    assert "e-stop relay silent" in log, log[-3000:]
    print(f"relay silent: {reason}")
    print("ok a silent e-stop relay damps")


def test_check_without_model_refuses_walk() -> None:
    out = _sil.run_in_netns("inner_check_without_model_refuses_walk", 128, 120, MODULE)
    assert "ok a mount check that cannot run refuses walk" in out


def test_wrong_imu_frame_refuses_walk() -> None:
    out = _sil.run_in_netns("inner_wrong_imu_frame_refuses_walk", 129, 120, MODULE)
    assert "ok a wrong IMU frame refuses walk" in out


def test_auto_walk_only_on_the_first_start_up() -> None:
    out = _sil.run_in_netns("inner_auto_walk_only_on_the_first_start_up", 130, 120, MODULE)
    assert "ok auto_walk acts on the first start-up only" in out


def test_silent_estop_relay_damps() -> None:
    out = _sil.run_in_netns("inner_silent_estop_relay_damps", 131, 120, MODULE)
    assert "ok a silent e-stop relay damps" in out


def test_wrong_imu_mount_refuses_walk() -> None:
    out = _sil.run_in_netns("inner_wrong_imu_mount_refuses_walk", 127, 120, MODULE)
    assert "ok wrong imu mount refuses walk" in out


def test_walk_does_not_survive_a_stop() -> None:
    out = _sil.run_in_netns("inner_walk_does_not_survive_a_stop", 123, 120, MODULE)
    assert "ok walk does not survive a stop" in out


def test_short_estop_pulse_damps() -> None:
    out = _sil.run_in_netns("inner_short_estop_pulse_damps", 124, 120, MODULE)
    assert "ok a short e-stop pulse damps" in out


def test_snap_zero_always_ramps() -> None:
    out = _sil.run_in_netns("inner_snap_zero_always_ramps", 125, 120, MODULE)
    assert "ok stand_snap_rad 0 always ramps" in out


def test_estop_flood_is_logged_bounded() -> None:
    out = _sil.run_in_netns("inner_estop_flood_is_logged_bounded", 126, 120, MODULE)
    assert "ok e-stop flood logged bounded" in out
