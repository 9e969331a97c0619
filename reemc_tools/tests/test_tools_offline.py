"""reemc_tools without DDS: bag files both ways with rosbags, play scheduling, remaps, teleop key
and joystick logic, the demo's script parser and summary."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore
from sim_bridge import msgs

from reemc_tools import bag, demo, teleop
from reemc_tools.topics import KNOWN_TOPICS, RANDOM_POLICY, command_ranges, ros_type_of_dds

TS = get_typestore(Stores.ROS2_JAZZY)


def _js(k: int) -> msgs.JointState:
    return msgs.JointState(
        header=msgs.Header(stamp=msgs.time_from_ns(k * 20_000_000), frame_id=""),
        name=["a", "b"],
        position=[0.1 * k, -0.2],
        velocity=[1.0, 2.0],
        effort=[],
    )


def test_project_bag_is_a_rosbag2_mcap_that_rosbags_reads(tmp_path):
    p = tmp_path / "b"
    with bag.BagWriter(p) as w:
        for t in ("/joint_states", "/cmd_vel", "/policy/state", "/sim/ground_truth"):
            w.add_topic(KNOWN_TOPICS[t])
        for k in range(5):
            w.write_msg("/joint_states", 1000 + k, _js(k))
        w.write_msg("/cmd_vel", 2000, msgs.Twist(linear=msgs.Vector3(x=0.5, y=0.0, z=0.0)))
        w.write_msg("/policy/state", 3000, msgs.String(data='{"mode": "WALKING"}'))
        w.write_msg("/sim/ground_truth", 4000, msgs.Odometry(child_frame_id="base_link"))
    files = sorted(x.name for x in p.iterdir())
    assert files == ["b.mcap", "metadata.yaml"]
    meta = (p / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta
    assert "offered_qos_profiles" in meta
    assert "reliability: best_effort" in meta  # sensor topics offered as sensor data
    raw = (p / "b.mcap").read_bytes()
    assert raw[:8] == b"\x89MCAP0\r\n"
    assert b"ros2msg" in raw
    assert b"ros2" in raw[:64]
    # rosbags decodes with the bag's embedded definitions only
    with AnyReader([p]) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types["/joint_states"] == "sensor_msgs/msg/JointState"
        got = [(c.topic, t, r.deserialize(d, c.msgtype)) for c, t, d in r.messages()]
    assert [g[1] for g in got] == sorted(g[1] for g in got)
    js = [m for tp, _, m in got if tp == "/joint_states"]
    assert [float(m.position[0]) for m in js] == pytest.approx([0.1 * k for k in range(5)])
    assert list(js[0].name) == ["a", "b"]
    tw = next(m for tp, _, m in got if tp == "/cmd_vel")
    assert tw.linear.x == 0.5
    odo = next(m for tp, _, m in got if tp == "/sim/ground_truth")
    assert odo.child_frame_id == "base_link"
    # and the payloads are byte-identical to rosbags' own CDR for the same message
    mine = list(bag.read_bag(p))
    assert [x.topic for x in mine] == [g[0] for g in got]
    for (tp, _, m), x in zip(got, mine, strict=True):
        assert bytes(TS.serialize_cdr(m, types[tp])) == x.cdr


def test_project_bag_decodes_with_the_mcap_library(tmp_path):
    """The mcap + mcap-ros2-support readers (what Foxglove builds on) decode every message from
    the embedded ros2msg schemas."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    p = tmp_path / "b"
    with bag.BagWriter(p) as w:
        w.add_topic(KNOWN_TOPICS["/joint_states"])
        w.add_topic(KNOWN_TOPICS["/imu/data"])
        for k in range(4):
            w.write_msg("/joint_states", 100 + 2 * k, _js(k))
            imu = msgs.Imu(header=msgs.Header(stamp=msgs.time_from_ns(k), frame_id="base_link"))
            imu.angular_velocity = msgs.Vector3(x=0.0, y=0.0, z=0.1 * k)
            w.write_msg("/imu/data", 101 + 2 * k, imu)
    with next(p.glob("*.mcap")).open("rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        assert r.get_header().profile == "ros2"
        got = [
            (s.name, s.encoding, c.topic, c.message_encoding, m.log_time, d)
            for s, c, m, d in r.iter_decoded_messages()
        ]
    assert [g[4] for g in got] == list(range(100, 108))
    assert {g[:4] for g in got} == {
        ("sensor_msgs/msg/JointState", "ros2msg", "/joint_states", "cdr"),
        ("sensor_msgs/msg/Imu", "ros2msg", "/imu/data", "cdr"),
    }
    js = [g[5] for g in got if g[2] == "/joint_states"]
    assert [m.position[0] for m in js] == pytest.approx([0.1 * k for k in range(4)])
    imus = [g[5] for g in got if g[2] == "/imu/data"]
    assert imus[3].angular_velocity.z == pytest.approx(0.3)
    assert imus[0].header.frame_id == "base_link"


def test_rosbags_written_bag_reads_back_into_twins(tmp_path):
    p = tmp_path / "rb"
    V3 = TS.types["geometry_msgs/msg/Vector3"]
    Tw = TS.types["geometry_msgs/msg/Twist"]
    with Writer(p, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        c = w.add_connection("/cmd_vel", "geometry_msgs/msg/Twist", typestore=TS)
        for k in range(3):
            m = Tw(linear=V3(x=0.1 * k, y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=-0.2))
            w.write(c, 10 + k, TS.serialize_cdr(m, "geometry_msgs/msg/Twist"))
    out = list(bag.read_bag(p))
    assert [m.t_ns for m in out] == [10, 11, 12]
    assert [m.decode().linear.x for m in out] == pytest.approx([0.0, 0.1, 0.2])
    assert out[0].decode().angular.z == -0.2
    assert bag.bag_topics(p) == {"/cmd_vel": "geometry_msgs/msg/Twist"}
    # a bare .mcap (no metadata.yaml) opens too
    bare = next(p.glob("*.mcap"))
    assert len(list(bag.read_bag(bare))) == 3


def test_existing_bag_is_not_overwritten(tmp_path):
    (tmp_path / "x").mkdir()
    with pytest.raises(FileExistsError):
        bag.BagWriter(tmp_path / "x")


def test_schedule_honours_timing_and_rate():
    ms = [
        bag.BagMessage("/a", "std_msgs/msg/String", t, b"")
        for t in (5_000_000_000, 5_500_000_000, 7_000_000_000)
    ]
    assert [o for o, _ in bag.schedule(ms, 1.0)] == pytest.approx([0.0, 0.5, 2.0])
    assert [o for o, _ in bag.schedule(ms, 2.0)] == pytest.approx([0.0, 0.25, 1.0])
    assert bag.schedule([], 1.0) == []
    with pytest.raises(ValueError, match="rate"):
        bag.schedule(ms, 0.0)


def test_parse_remaps():
    assert bag.parse_remaps(["/cmd_vel:=/robot/cmd_vel"]) == {"/cmd_vel": "/robot/cmd_vel"}
    with pytest.raises(ValueError, match="remap"):
        bag.parse_remaps(["cmd_vel=/x"])


def test_dds_type_names_map_back():
    assert ros_type_of_dds("sensor_msgs::msg::dds_::JointState_") == "sensor_msgs/msg/JointState"
    assert ros_type_of_dds("foo::msg::dds_::Bar_") is None


# ---------------------------------------------------------------------------------------------
# teleop


def _limits():
    return command_ranges(RANDOM_POLICY)


def test_command_ranges_come_from_the_contract():
    lo, hi = _limits()
    assert lo == [-0.3, -0.3, -0.5]
    assert hi == [1.0, 0.3, 0.5]


def test_keyboard_layout_and_clamping():
    lo, hi = _limits()
    k = teleop.KeyTeleop(lo, hi, speed=0.5, turn=0.5)
    k.press("i")
    assert k.command() == [0.5, 0.0, 0.0]
    k.press("u")  # forward + turn left
    assert k.command() == [0.5, 0.0, 0.5]
    k.press(",")  # backwards: clamped to -0.3
    assert k.command() == [-0.3, 0.0, 0.0]
    k.press("J")  # holonomic: strafe left, clamped to 0.3
    assert k.command() == [0.0, 0.3, 0.0]
    k.press("L")
    assert k.command() == [0.0, -0.3, 0.0]
    k.press("k")
    assert k.command() == [0.0, 0.0, 0.0]
    k.press("i")
    for _ in range(50):
        k.press("w")  # linear speed up, capped at the largest limit (1.0)
    assert k.speed == pytest.approx(1.0)
    assert k.command() == [1.0, 0.0, 0.0]
    k.press("x")
    assert k.speed == pytest.approx(0.9)
    t0 = k.turn
    k.press("c")
    assert k.turn == pytest.approx(0.9 * t0)
    k.press("z")
    assert k.speed == pytest.approx(0.81)
    assert k.turn == pytest.approx(0.81 * t0)
    k.press("a")  # any other key stops
    assert k.command() == [0.0, 0.0, 0.0]
    assert not k.quit
    k.press("\x03")
    assert k.quit


def test_joystick_events_map_to_clamped_commands():
    lo, hi = _limits()
    j = teleop.JoyTeleop(lo, hi)

    def ev(typ: int, num: int, val: int) -> bytes:
        return struct.pack("<IhBB", 0, val, typ, num)

    j.feed(ev(teleop.JS_AXIS | teleop.JS_INIT, 1, -32767))  # left stick fully up
    assert j.command() == [0.0, 0.0, 0.0]  # enable button not held
    j.feed(ev(teleop.JS_BUTTON, 4, 1))
    assert j.command() == pytest.approx([1.0, 0.0, 0.0], abs=1e-4)
    j.feed(ev(teleop.JS_AXIS, 1, 32767))  # fully down: the backward limit
    assert j.command()[0] == pytest.approx(-0.3, abs=1e-4)
    j.feed(ev(teleop.JS_AXIS, 0, -16384))  # half left
    j.feed(ev(teleop.JS_AXIS, 3, 32767))  # right stick right: turn clockwise
    c = j.command()
    assert c[1] == pytest.approx(0.15, abs=1e-3)
    assert c[2] == pytest.approx(-0.5, abs=1e-4)
    j.feed(ev(teleop.JS_AXIS, 0, 1000))  # inside the dead zone
    assert j.command()[1] == 0.0
    j.feed(ev(teleop.JS_BUTTON, 4, 0))
    assert j.command() == [0.0, 0.0, 0.0]


def test_gamepad_loop_reads_a_js_device(tmp_path):
    """run_gamepad on a file of js_event records (what /dev/input/js0 delivers)."""
    lo, hi = _limits()
    dev = tmp_path / "js0"
    dev.write_bytes(
        struct.pack("<IhBB", 0, 1, teleop.JS_BUTTON, 4)
        + struct.pack("<IhBB", 0, -32767, teleop.JS_AXIS, 1)
    )
    sent: list[list[float]] = []
    with dev.open("rb", buffering=0) as f:
        teleop.run_gamepad(teleop.JoyTeleop(lo, hi), f, sent.append, rate_hz=100.0, duration_s=0.2)
    assert any(c == pytest.approx([1.0, 0.0, 0.0], abs=1e-4) for c in sent), sent[:5]
    assert sent[-1] == [0.0, 0.0, 0.0]  # stops on exit


def test_keyboard_loop_from_a_pipe():
    import os

    lo, hi = _limits()
    r, w = os.pipe()
    os.write(w, b"iq")
    sent: list[list[float]] = []

    class Out:
        def write(self, s: str) -> None:
            pass

        def flush(self) -> None:
            pass

    with os.fdopen(r, "rb", buffering=0) as stream:
        teleop.run_keyboard(
            teleop.KeyTeleop(lo, hi), sent.append, 100.0, stream=stream, out=Out(), duration_s=0.3
        )
    os.close(w)
    assert [0.55, 0.0, 0.0] in [[round(v, 6) for v in c] for c in sent], sent[:5]
    assert sent[-1] == [0.0, 0.0, 0.0]


# ---------------------------------------------------------------------------------------------
# demo


def test_parse_script():
    s = demo.parse_script("stand:4:0,0,0; walk:10:1,0,0;quiet:2:none")
    assert [x.name for x in s] == ["stand", "walk", "quiet"]
    assert s[1].command == (1.0, 0.0, 0.0)
    assert s[2].publish is False
    with pytest.raises(ValueError, match="vx,vy,wz"):
        demo.parse_script("x:1:1,2")
    assert demo.segment_at(s, 3.9)[1].name == "stand"
    assert demo.segment_at(s, 4.0)[1].name == "walk"
    assert demo.segment_at(s, 99.0)[1].name == "quiet"


def test_summary_of_a_synthetic_walk():
    script = demo.parse_script("stand:2:0,0,0;fwd:4:0.5,0,0;turn:2:0,0,0.5")
    tr = demo.Track()
    x = yaw = 0.0
    for k in range(400):
        t = k * 0.02
        seg = demo.segment_at(script, t)[1]
        vx, wz = seg.command[0], seg.command[2]
        tr.t.append(t)
        tr.x.append(x)
        tr.y.append(0.0)
        tr.z.append(0.8 if t < 7.5 else 0.6)  # falls at 7.5 s
        tr.yaw.append(math.remainder(yaw, math.tau))
        tr.vx.append(vx)
        tr.vy.append(0.0)
        tr.wz.append(wz)
        x += vx * 0.02
        yaw += wz * 0.02
    tr.t.append(tr.t[-1])  # a republished sample is ignored
    for f in ("x", "y", "z", "yaw", "vx", "vy", "wz"):
        getattr(tr, f).append(getattr(tr, f)[-1])
    tr.states = [
        {"mode": "STANDING", "last_transition": {"from": "WAITING", "to": "STANDING", "at": 0.0}},
        {"mode": "WALKING", "last_transition": {"from": "STANDING", "to": "WALKING", "at": 1.5}},
        {"mode": "WALKING", "last_transition": {"from": "STANDING", "to": "WALKING", "at": 1.5}},
    ]
    s = demo.summarize(tr, script)
    assert s["ground_truth_samples"] == 400
    assert s["distance_walked_m"] == pytest.approx(2.0, abs=0.02)
    assert s["falls"] == 1
    fwd, turn = s["segments"][1], s["segments"][2]
    assert fwd["rms_error"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)
    assert fwd["forward_m"] == pytest.approx(2.0, abs=0.02)
    assert turn["yaw_change_rad"] == pytest.approx(1.0, abs=0.02)
    assert [t["to"] for t in s["transitions"]] == ["STANDING", "WALKING"]
    assert s["final_mode"] == "WALKING"
    text = demo.format_summary(s, RANDOM_POLICY, trained=False)
    assert "NOT A TRAINED POLICY" in text
    assert "fwd" in text


def test_plot_writes_a_png(tmp_path):
    script = demo.parse_script("a:1:0,0,0;b:1:1,0,0")
    tr = demo.Track()
    for k in range(100):
        tr.t.append(k * 0.02)
        for f, v in (
            ("x", k * 0.01),
            ("y", 0.0),
            ("z", 0.8),
            ("yaw", 0.0),
            ("vx", 0.5),
            ("vy", 0.0),
            ("wz", 0.0),
        ):
            getattr(tr, f).append(v)
    demo.plot(tr, script, tmp_path / "p.png", "test")
    assert (tmp_path / "p.png").read_bytes()[:4] == b"\x89PNG"
    assert np.isfinite(tr.x).all()
