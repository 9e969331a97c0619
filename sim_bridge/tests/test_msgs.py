"""The Cyclone twins serialise byte for byte like ROS 2 Jazzy (rosbags' typestore)."""

import dataclasses
import json

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from sim_bridge import msgs
from sim_bridge.bridge import snapshot_to_messages
from sim_bridge.sim import NoiseConfig, Sim, SimConfig
from sim_bridge.tool import golden_messages
from sim_bridge.tool import main as tool_main

TS = get_typestore(Stores.ROS2_JAZZY)


def to_rosbags(obj, type_name: str):
    """Our twin -> the equivalent rosbags message object (recursively, by .msg field name)."""
    cls = TS.types[type_name]
    return cls(
        **{
            name: _convert(getattr(obj, name), type_name, name)
            for name, _ in TS.fielddefs[type_name][1]
        }
    )


def _field_types(type_name: str) -> dict[str, tuple]:
    fields = TS.fielddefs[type_name][1]
    return {name: desc for name, desc in fields}


def _convert(v, type_name: str, field: str):
    desc = _field_types(type_name)[field]
    kind, detail = desc
    # rosbags field descriptors: (Nodetype, ...). 1 = BASE, 2 = NAME, 3 = ARRAY, 4 = SEQUENCE
    if kind == 2:
        return to_rosbags(v, detail)
    if kind in (3, 4):
        inner = detail[0]
        if inner[0] == 2:
            return [to_rosbags(x, inner[1]) for x in v]
        base = inner[1][0]
        if base == "string":
            return list(v)
        dtype = {
            "float64": np.float64,
            "float32": np.float32,
            "uint8": np.uint8,
            "char": np.uint8,
            "int32": np.int32,
            "uint32": np.uint32,
        }[base]
        return np.asarray(v, dtype=dtype)
    return v


def ros_name(twin: type) -> str:
    pkg, _, _, t = twin.__idl_typename__.split("::")
    return f"{pkg}/msg/{t[:-1]}"


def test_type_names_are_ros2_mangled():
    for name, cls in msgs.ROS_TYPES.items():
        assert ros_name(cls) == name
        assert cls.__idl_annotations__.get("extensibility") == "final", name
        assert name in TS.types, name


@pytest.mark.parametrize("type_name", sorted(golden_messages()))
def test_golden_cdr_matches_rosbags(type_name):
    m = golden_messages()[type_name]
    ours = m.serialize()
    theirs = bytes(TS.serialize_cdr(to_rosbags(m, type_name), type_name))
    assert ours[:4] == b"\x00\x01\x00\x00"  # CDR little endian, plain (XCDR1)
    assert ours == theirs
    back = type(m).deserialize(ours)  # (uint8 arrays come back as bytes)
    assert back.serialize() == ours


def test_field_order_matches_msg_definitions():
    for name, cls in msgs.ROS_TYPES.items():
        ours = [f.name for f in dataclasses.fields(cls)]
        theirs = [f for f, _ in TS.fielddefs[name][1]]
        assert ours == theirs, name


def test_time_helpers():
    assert msgs.time_from_ns(3_020_000_001) == msgs.Time(sec=3, nanosec=20_000_001)
    assert msgs.ns_from_time(msgs.Time(sec=3, nanosec=5)) == 3_000_000_005
    with pytest.raises(ValueError, match="negative"):
        msgs.time_from_ns(-1)


def test_snapshot_to_messages_carries_the_snapshot():
    sim = Sim(SimConfig(noise=NoiseConfig(gyro_std=0.1, acc_std=0.2, orientation_std=0.05)))
    for _ in range(7):
        sim.step_control_period()
    s = sim.read_sensors()
    m = snapshot_to_messages(s, 0.1, 0.2, 0.05)
    stamp = msgs.Time(sec=0, nanosec=140_000_000)
    for x in (m.joint_states, m.imu, m.left_ft, m.right_ft, m.ground_truth):
        assert x.header.stamp == stamp
    assert m.clock.clock == stamp
    assert m.joint_states.name == list(sim.joint_names)
    assert m.joint_states.position == s.joints.position.tolist()
    assert m.joint_states.effort == s.joints.effort.tolist()
    q = s.imu.orientation_wxyz
    o = m.imu.orientation
    assert (o.w, o.x, o.y, o.z) == tuple(q)  # ROS order x, y, z, w
    assert m.imu.header.frame_id == "base_link"
    assert m.imu.angular_velocity_covariance[0] == pytest.approx(0.01)
    assert m.imu.linear_acceleration_covariance[4] == pytest.approx(0.04)
    assert m.left_ft.header.frame_id == "left_sole_link"
    assert m.right_ft.wrench.force.z == s.right_foot.force[2]
    assert m.ground_truth.child_frame_id == "base_link"
    assert m.ground_truth.pose.pose.position.z == s.ground_truth.position[2]
    assert m.ground_truth.twist.twist.linear.x == s.ground_truth.linear_velocity_base[0]
    for x in (m.joint_states, m.imu, m.ground_truth):
        assert type(x).deserialize(x.serialize()) == x


def test_golden_tool_writes_payloads(tmp_path):
    assert tool_main(["golden", str(tmp_path)]) == 0
    files = sorted(p.name for p in tmp_path.glob("*.cdr"))
    assert "sensor_msgs__JointState.cdr" in files
    js = json.loads((tmp_path / "sensor_msgs__JointState.json").read_text())
    raw = (tmp_path / "sensor_msgs__JointState.cdr").read_bytes()
    assert msgs.JointState.deserialize(raw).name == js["name"]
