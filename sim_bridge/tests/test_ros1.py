"""sim_bridge.ros1: Debian's ROS 1 from the venv, network safety, the messages' conversions.

Offline: no master, no network (the ROS 1 graph tests are tests/test_bridge_ros1.py).
"""

from __future__ import annotations

import importlib.util
import io
import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from sim_bridge import msgs, ros1

ROOT = Path(__file__).resolve().parents[2]


def test_the_apt_packages_are_the_ones_sysdeps_installs():
    text = (ROOT / "launch_scripts" / "_sysdeps.sh").read_text()
    block = re.search(r"local ros1=\((.*?)\)", text, re.S)
    assert block is not None
    assert tuple(block.group(1).split()) == ros1.APT_PACKAGES


def test_ensure_appends_debians_dist_packages_so_the_venv_wins():
    code = (
        "import sys; from sim_bridge import ros1; ros1.ensure(); "
        "import numpy, rospy, genpy, rosbag, sensor_msgs.msg, trajectory_msgs.msg; "
        "print(sys.path[-1]); print(numpy.__file__); print(rospy.__file__)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == str(ros1.DEBIAN_DIST_PACKAGES)
    assert not out[1].startswith(str(ros1.DEBIAN_DIST_PACKAGES))  # the venv's numpy
    assert out[2].startswith(str(ros1.DEBIAN_DIST_PACKAGES))


def test_ensure_names_the_apt_packages_when_ros1_is_missing(tmp_path):
    code = f"from sim_bridge import ros1; ros1.ensure({str(tmp_path)!r})"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode != 0
    assert "Ros1Unavailable" in r.stderr
    assert "apt-get install --no-install-recommends ros-core python3-rosmaster" in r.stderr
    assert "_sysdeps.sh" in r.stderr


def test_network_stays_on_loopback_unless_allowed():
    env: dict[str, str] = {}
    assert "loopback only" in ros1.configure_network(env)
    assert env == {"ROS_MASTER_URI": "http://127.0.0.1:11311", "ROS_IP": "127.0.0.1"}
    env = {"ROS_MASTER_URI": "http://localhost:5000", "ROS_HOSTNAME": "localhost"}
    ros1.configure_network(env)
    assert env["ROS_IP"] == "127.0.0.1"
    for bad, what in (
        ({"ROS_MASTER_URI": "http://reemc-1c:11311"}, "not on loopback"),
        ({"ROS_MASTER_URI": "http://127.0.0.1:1", "ROS_IP": "10.68.0.2"}, "ROS_IP=10.68.0.2"),
        ({"ROS_HOSTNAME": "reemc-1c"}, "ROS_HOSTNAME=reemc-1c"),
        ({"ROS_MASTER_URI": "127.0.0.1:11311"}, "expected http://HOST:PORT"),
    ):
        with pytest.raises(ros1.Ros1ConfigError, match=what):
            ros1.configure_network(dict(bad))
    allowed = {"ROS_MASTER_URI": "http://reemc-1c:11311", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert "network allowed" in ros1.configure_network(allowed)
    assert "ROS_IP" not in allowed  # the network is the user's


def _examples() -> list[object]:
    stamp = msgs.Time(sec=12, nanosec=340_000_000)
    header = msgs.Header(stamp=stamp, frame_id="imu_link")
    v = msgs.Vector3(x=0.1, y=-0.2, z=9.81)
    point = msgs.JointTrajectoryPoint(
        positions=[0.1, -0.2],
        velocities=[0.0, 1.5],
        time_from_start=msgs.Duration(sec=0, nanosec=20_000_000),
    )
    return [
        msgs.JointState(
            header=header, name=["a", "b"], position=[1.0, -2.5], velocity=[], effort=[3.0, 4.0]
        ),
        msgs.Imu(
            header=header,
            orientation=msgs.Quaternion(x=1.0, y=0.0, z=0.0, w=0.0),
            orientation_covariance=[float(i) for i in range(9)],
            angular_velocity=v,
            linear_acceleration=v,
        ),
        msgs.WrenchStamped(header=header, wrench=msgs.Wrench(force=v, torque=v)),
        msgs.Odometry(header=header, child_frame_id="base_link"),
        msgs.Clock(clock=stamp),
        msgs.String(data="walk"),
        msgs.Bool(data=True),
        msgs.Twist(linear=v, angular=v),
        msgs.JointTrajectory(header=header, joint_names=["a", "b"], points=[point, point]),
        msgs.Float64MultiArray(
            layout=msgs.MultiArrayLayout(
                dim=[msgs.MultiArrayDimension(label="x", size=2, stride=2)]
            ),
            data=[math.pi, 2.0],
        ),
    ]


@pytest.mark.parametrize("m", _examples(), ids=lambda m: type(m).__name__)
def test_a_twin_goes_through_ros1_bytes_and_back_unchanged(m):
    ros1.ensure()
    r = ros1.to_ros1(m)
    assert r._type == ros1._ros1_name(type(m))
    buf = io.BytesIO()
    r.serialize(buf)
    back = type(r)()
    back.deserialize(buf.getvalue())
    assert ros1.from_ros1(back) == m


def _golden() -> Any:
    path = ROOT / "msgs" / "tests" / "ros1_golden.py"
    spec = importlib.util.spec_from_file_location("ros1_golden", path)
    assert spec is not None
    assert spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_ros1_golden_fixtures_are_what_debians_genpy_writes():
    """msgs/tests/ros1_golden.json and msgs/ros1/**/*.msg are the generator's output now
    (`.venv/bin/python msgs/tests/ros1_golden.py` rewrites them)."""
    assert _golden().main(["--check"]) == 0


def test_each_golden_example_reads_back_as_its_value():
    ros1.ensure()
    g = _golden()
    doc = json.loads((ROOT / "msgs" / "tests" / "ros1_golden.json").read_text())
    assert set(g.EXAMPLES) <= set(doc["types"])
    for name, t in doc["types"].items():
        cls = ros1.message_class(name)
        assert t["md5sum"] == cls._md5sum
        assert (ROOT / t["msg_file"]).read_bytes() == (
            Path("/usr/share") / name.split("/")[0] / "msg" / f"{name.split('/')[1]}.msg"
        ).read_bytes()
        for ex in t["examples"]:
            m = cls()
            m.deserialize(bytes.fromhex(ex["hex"]))
            assert m == g.build(name, ex["value"]), (name, ex["name"])
