"""The user tools over DDS, each scenario in its own `unshare -n` namespace: `bag record` /
`bag play` (timing, rate, loop, topic selection, remapping) and `teleop` (keyboard from a pipe,
gamepad from a js-event stream), all through their command lines."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import _sil

MODULE = "test_tools_dds"


def _cli(tool: str, *args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", f"reemc_tools.{tool}", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def _reader(o: _sil.Observer, topic: str, typ: type):
    from cyclonedds.topic import Topic
    from sim_bridge import dds

    return dds.Reader(o.dp, Topic(o.dp, dds.dds_topic_name(topic), typ), dds.reliable_qos(10_000))


def _collect(r, seconds: float) -> list[tuple[float, object]]:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        for m in r.take(0.01, 1000):
            out.append((time.monotonic(), m))
    return out


def inner_bag_cli() -> None:
    _sil.assert_netns()
    from reemc_tools.bag import BagWriter, read_bag
    from reemc_tools.topics import KNOWN_TOPICS
    from sim_bridge import msgs

    d = Path(tempfile.mkdtemp())
    src = d / "src"
    with BagWriter(src) as w:
        w.add_topic(KNOWN_TOPICS["/cmd_vel"])
        w.add_topic(KNOWN_TOPICS["/policy/operator"])
        for k in range(20):  # 10 Hz for 2 s, distinct values
            w.write_msg(
                "/cmd_vel", 10**18 + k * 100_000_000, msgs.Twist(linear=msgs.Vector3(x=k / 100))
            )
            w.write_msg("/policy/operator", 10**18 + k * 100_000_000 + 1, msgs.String(data=f"n{k}"))
    o = _sil.Observer()
    r_b = _reader(o, "/cmd_vel_b", msgs.Twist)
    r_a = _reader(o, "/cmd_vel", msgs.Twist)
    r_op = _reader(o, "/policy/operator", msgs.String)

    # rate 2, only /cmd_vel, remapped to /cmd_vel_b
    p = _cli(
        "bag",
        "play",
        str(src),
        "--rate",
        "2",
        "--topics",
        "/cmd_vel",
        "--remap",
        "/cmd_vel:=/cmd_vel_b",
        "--wait-for-readers",
        "10",
    )
    got = _collect(r_b, 4.0)
    out = p.communicate(timeout=20)[0]
    assert p.returncode == 0, out
    xs = [round(m.linear.x, 6) for _, m in got]
    assert xs == [k / 100 for k in range(20)], (xs, out)
    span = got[-1][0] - got[0][0]
    assert 0.75 <= span <= 1.4, f"19 gaps of 0.1 s at rate 2 took {span:.2f} s"
    assert not r_a.take(0.0) and not r_op.take(0.0), "selection/remap leaked other topics"

    # --loop repeats until interrupted
    p = _cli(
        "bag",
        "play",
        str(src),
        "--rate",
        "10",
        "--loop",
        "--topics",
        "/policy/operator",
        "--wait-for-readers",
        "10",
    )
    got = _collect(r_op, 2.5)
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=20)
    assert len(got) > 25, len(got)
    assert [m.data for _, m in got[:20]] == [f"n{k}" for k in range(20)]

    # record selects topics; the bag reads back with the recorded values
    rec_dir = d / "rec"
    matched = o.cmd_vel.get_publication_matched_status().current_count  # our own reader
    rec = _cli("bag", "record", "-o", str(rec_dir), "/cmd_vel", "/joint_states")
    # a Twist written before the recorder's reader matched is lost (volatile): wait for it,
    # not for a fixed time a loaded machine may not keep
    end = time.monotonic() + 30.0
    while o.cmd_vel.get_publication_matched_status().current_count <= matched:
        assert time.monotonic() < end, "bag record never subscribed to /cmd_vel"
        time.sleep(0.05)
    for k in range(30):
        o.twist(k / 10, 0.0, 0.0)
        o.send_operator("walk")  # not selected: must not be recorded
        time.sleep(0.02)
    time.sleep(0.5)
    rec.send_signal(signal.SIGINT)
    out = rec.communicate(timeout=20)[0]
    assert rec.returncode == 0, out
    vals = [round(m.decode().linear.x, 6) for m in read_bag(rec_dir, ["/cmd_vel"])]
    assert vals == [k / 10 for k in range(30)], (vals, out)
    from reemc_tools.bag import bag_topics

    assert set(bag_topics(rec_dir)) == {"/cmd_vel", "/joint_states"}
    info = subprocess.run(
        [sys.executable, "-m", "reemc_tools.bag", "info", str(rec_dir)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "/cmd_vel" in info and "geometry_msgs/msg/Twist" in info, info
    print("ok bag cli")


def test_bag_record_and_play_command_lines():
    out = _sil.run_in_netns("inner_bag_cli", 79, 180, MODULE)
    assert "ok bag cli" in out


def inner_teleop_cli() -> None:
    _sil.assert_netns()
    from sim_bridge import msgs

    o = _sil.Observer()
    r = _reader(o, "/cmd_vel", msgs.Twist)
    # keyboard, keys from a pipe: i (0.5 forward), q (x1.1), J (strafe left, clamped 0.3), k
    p = _cli(
        "teleop", "--mode", "keyboard", "--rate", "20", "--duration", "6", stdin=subprocess.PIPE
    )
    # keys are read between two publishes: send them once teleop publishes (its start-up on
    # a loaded machine can take longer than any fixed sleep)
    end = time.monotonic() + 30.0
    while not r.take(0.05, 1000):
        assert time.monotonic() < end, "teleop never published /cmd_vel"
    got = []
    for key in ("i", "q", "J", "k"):
        p.stdin.write(key)
        p.stdin.flush()
        got += _collect(r, 0.6)
    p.stdin.close()  # EOF = quit
    p.wait(timeout=20)
    cmds = [(round(m.linear.x, 4), round(m.linear.y, 4), round(m.angular.z, 4)) for _, m in got]
    for want in ((0.5, 0.0, 0.0), (0.55, 0.0, 0.0), (0.0, 0.3, 0.0), (0.0, 0.0, 0.0)):
        assert want in cmds, (want, sorted(set(cmds)))
    # republished while a key is held (the node zeroes a command older than cmd_timeout_s)
    assert cmds.count((0.55, 0.0, 0.0)) >= 5, cmds

    # gamepad: js events on a FIFO (what /dev/input/js0 delivers)
    fifo = Path(tempfile.mkdtemp()) / "js0"
    os.mkfifo(fifo)
    p = _cli(
        "teleop", "--mode", "gamepad", "--device", str(fifo), "--rate", "20", "--duration", "5"
    )
    with fifo.open("wb", buffering=0) as f:
        end = time.monotonic() + 30.0
        while not r.take(0.05, 1000):  # publishing: its events now reach /cmd_vel
            assert time.monotonic() < end, "teleop (gamepad) never published /cmd_vel"
        f.write(struct.pack("<IhBB", 0, 1, 0x01, 4))  # hold LB (enable)
        f.write(struct.pack("<IhBB", 0, -32767, 0x02, 1))  # left stick fully up
        f.write(struct.pack("<IhBB", 0, 32767, 0x02, 3))  # right stick fully right
        got = _collect(r, 1.5)
    p.communicate(timeout=20)
    cmds = [(round(m.linear.x, 3), round(m.linear.y, 3), round(m.angular.z, 3)) for _, m in got]
    assert (1.0, 0.0, -0.5) in cmds, sorted(set(cmds))
    print("ok teleop cli")


def test_teleop_keyboard_and_gamepad_command_lines():
    out = _sil.run_in_netns("inner_teleop_cli", 80, 180, MODULE)
    assert "ok teleop cli" in out


_LISTEN = """
import sys, time
sys.path.insert(0, {tests!r})
import _sil
from sim_bridge import msgs
o = _sil.Observer()
r = __import__("test_tools_dds")._reader(o, "/cmd_vel", msgs.Twist)
got = __import__("test_tools_dds")._collect(r, 8.0)
print("GOT", sorted({{round(m.linear.x, 3) for _, m in got}}), len(got))
"""


def inner_teleop_join() -> None:
    """`teleop --join OUT` publishes inside the namespace whose pid OUT/netns.pid names (what
    `demo --interactive` writes), and nowhere else."""
    _sil.assert_netns()
    from sim_bridge import msgs

    here = Path(__file__).resolve().parent
    inner = subprocess.Popen(["unshare", "-n", "bash", "-c", "ip link set lo up; exec sleep 60"])
    try:
        time.sleep(0.5)
        out = Path(tempfile.mkdtemp())
        (out / "netns.pid").write_text(str(inner.pid))
        listener = subprocess.Popen(
            [
                "nsenter",
                f"--net=/proc/{inner.pid}/ns/net",
                sys.executable,
                "-c",
                _LISTEN.format(tests=str(here)),
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            cwd=here,
            env=dict(os.environ, SIM_BRIDGE_TEST_NETNS="1"),
        )
        o = _sil.Observer()  # in the outer namespace: must see nothing
        r = _reader(o, "/cmd_vel", msgs.Twist)
        time.sleep(1.5)
        p = _cli(
            "teleop",
            "--join",
            str(out),
            "--mode",
            "keyboard",
            "--duration",
            "4",
            stdin=subprocess.PIPE,
        )
        time.sleep(2.0)
        p.stdin.write("i")
        p.stdin.flush()
        outer = _collect(r, 3.0)
        p.stdin.close()
        p.wait(timeout=20)
        text = listener.communicate(timeout=30)[0]
    finally:
        inner.kill()
        inner.wait()
    assert "GOT" in text, text[-2000:]
    assert "0.5" in text.split("GOT", 1)[1], text[-500:]
    assert not outer, f"{len(outer)} Twists reached the outer namespace"
    print("ok teleop join")


def test_teleop_joins_a_running_demo_namespace():
    out = _sil.run_in_netns("inner_teleop_join", 60, 120, MODULE)
    assert "ok teleop join" in out
