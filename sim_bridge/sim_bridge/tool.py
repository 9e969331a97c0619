"""`sim_bridge_tool`: small ROS 2-over-DDS helpers for tests and people (no ROS install).

  echo TOPIC            print messages (JSON lines) of a known topic or --type
  pub-joint-commands    publish a sensor_msgs/JointState command by name
  respond               a toy lockstep controller: answer every /joint_states with a command
                        stamped with the sample's stamp (default pose + optional sine)
  nodes                 list nodes announced on ros_discovery_info (like `ros2 node list`)
  golden OUTDIR         write CDR payloads of reference messages from the Cyclone twins

Every command that opens DDS applies the loopback config first (see sim_bridge.dds).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from sim_bridge import msgs

#: default ROS type of the topics the project uses
KNOWN_TOPICS: dict[str, str] = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/joint_commands": "sensor_msgs/msg/JointState",
    "/imu/data": "sensor_msgs/msg/Imu",
    "/left_ankle_ft": "geometry_msgs/msg/WrenchStamped",
    "/right_ankle_ft": "geometry_msgs/msg/WrenchStamped",
    "/clock": "rosgraph_msgs/msg/Clock",
    "/sim/ground_truth": "nav_msgs/msg/Odometry",
    "/sim/reset": "std_msgs/msg/String",
    "/cmd_vel": "geometry_msgs/msg/Twist",
    "/rosout": "rcl_interfaces/msg/Log",
}


def to_jsonable(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list | tuple):
        return [to_jsonable(x) for x in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj


def _participant(domain: int | None) -> tuple[Any, int]:
    from sim_bridge import dds

    dds.configure_cyclone()
    d = domain if domain is not None else dds.domain_id_from_env()
    return dds.make_participant(d), d


def cmd_echo(a: argparse.Namespace) -> int:
    from cyclonedds.topic import Topic

    from sim_bridge import dds

    type_name = a.type or KNOWN_TOPICS.get(a.topic)
    if type_name is None or type_name not in msgs.ROS_TYPES:
        print(
            f"unknown type for {a.topic}; pass --type (one of {sorted(msgs.ROS_TYPES)})",
            file=sys.stderr,
        )
        return 2
    dp, _ = _participant(a.domain)
    qos = dds.reliable_qos(depth=100) if a.reliable else dds.sensor_qos(depth=100)
    r = dds.Reader(dp, Topic(dp, dds.dds_topic_name(a.topic), msgs.ROS_TYPES[type_name]), qos)
    n = 0
    end = time.monotonic() + a.timeout
    while time.monotonic() < end and (a.count <= 0 or n < a.count):
        for s in r.take(min(0.1, max(0.0, end - time.monotonic()))):
            print(json.dumps(to_jsonable(s)), flush=True)
            n += 1
            if 0 < a.count <= n:
                break
    return 0 if n > 0 or a.count <= 0 else 1


def cmd_pub_joint_commands(a: argparse.Namespace) -> int:
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from sim_bridge import dds

    dp, _ = _participant(a.domain)
    w = DataWriter(
        dp, Topic(dp, dds.dds_topic_name(a.topic), msgs.JointState), qos=dds.reliable_qos()
    )
    names = [x for x in a.names.split(",") if x]
    pos = [float(x) for x in a.positions.split(",") if x]
    end = time.monotonic() + a.wait
    while w.get_publication_matched_status().current_count == 0 and time.monotonic() < end:
        time.sleep(0.01)
    for _ in range(a.repeat):
        w.write(
            msgs.JointState(
                header=msgs.Header(stamp=msgs.time_from_ns(a.stamp_ns)), name=names, position=pos
            )
        )
        time.sleep(a.interval)
    time.sleep(0.2)  # let reliable delivery finish before the participant goes away
    return 0


def run_responder(
    domain: int | None,
    duration_s: float,
    sine_joint: str | None = None,
    amplitude: float = 0.2,
    frequency_hz: float = 1.0,
    max_answers: int | None = None,
) -> int:
    """Answer each /joint_states sample with targets stamped with its stamp. Returns answers."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    from sim_bridge import dds
    from sim_bridge.sim import Sim

    sim = Sim()  # only for the MJCF's joint names and default pose
    default = dict(zip(sim.joint_names, sim.default_pose.tolist(), strict=True))
    dp, _ = _participant(domain)
    w = DataWriter(dp, Topic(dp, "rt/joint_commands", msgs.JointState), qos=dds.reliable_qos())
    r = dds.Reader(dp, Topic(dp, "rt/joint_states", msgs.JointState), dds.sensor_qos(depth=10))
    graph = dds.GraphAnnouncer(dp, "sim_bridge_responder")  # keep: its writer holds the data
    graph.announce([r.reader], [w])
    answers = 0
    last = -1
    end = time.monotonic() + duration_s
    while time.monotonic() < end and (max_answers is None or answers < max_answers):
        for js in r.take(0.05):
            t_ns = msgs.ns_from_time(js.header.stamp)
            if t_ns == last:
                continue  # a republished sample: already answered
            last = t_ns
            targets = dict(default)
            if sine_joint:
                targets[sine_joint] += amplitude * math.sin(
                    2 * math.pi * frequency_hz * t_ns * 1e-9
                )
            names = list(reversed(list(targets)))  # by name, never by position
            w.write(
                msgs.JointState(
                    header=msgs.Header(stamp=js.header.stamp),
                    name=names,
                    position=[targets[n] for n in names],
                )
            )
            answers += 1
    return answers


def cmd_respond(a: argparse.Namespace) -> int:
    n = run_responder(a.domain, a.duration, a.sine_joint, a.amplitude, a.frequency)
    print(json.dumps({"answers": n}))
    return 0


def cmd_nodes(a: argparse.Namespace) -> int:
    from sim_bridge import dds

    dp, _ = _participant(a.domain)
    for gid, nodes in sorted(dds.graph_nodes(dp, a.wait).items()):
        for n in nodes:
            print(f"{n}\t{gid}")
    return 0


def golden_messages() -> dict[str, Any]:
    """Reference messages, one per type on the project's wire (values exercise every field)."""
    h = msgs.Header(stamp=msgs.Time(sec=12, nanosec=340_000_000), frame_id="base_link")
    return {
        "sensor_msgs/msg/JointState": msgs.JointState(
            header=h,
            name=["leg_left_1_joint", "leg_right_4_joint"],
            position=[0.1, -0.25],
            velocity=[1.5, -2.0],
            effort=[10.0, -20.5],
        ),
        "sensor_msgs/msg/Imu": msgs.Imu(
            header=h,
            orientation=msgs.Quaternion(x=0.01, y=-0.02, z=0.03, w=0.999),
            orientation_covariance=[float(i) for i in range(9)],
            angular_velocity=msgs.Vector3(x=0.1, y=0.2, z=0.3),
            angular_velocity_covariance=[0.5] * 9,
            linear_acceleration=msgs.Vector3(x=0.0, y=0.1, z=9.81),
            linear_acceleration_covariance=[0.25] * 9,
        ),
        "geometry_msgs/msg/WrenchStamped": msgs.WrenchStamped(
            header=dataclasses.replace(h, frame_id="left_sole_link"),
            wrench=msgs.Wrench(
                force=msgs.Vector3(x=1.0, y=-2.0, z=398.0),
                torque=msgs.Vector3(x=0.5, y=-6.25, z=0.0),
            ),
        ),
        "rosgraph_msgs/msg/Clock": msgs.Clock(clock=msgs.Time(sec=3, nanosec=20_000_000)),
        "nav_msgs/msg/Odometry": msgs.Odometry(
            header=dataclasses.replace(h, frame_id="world"),
            child_frame_id="base_link",
            pose=msgs.PoseWithCovariance(
                pose=msgs.Pose(
                    position=msgs.Point(x=1.0, y=2.0, z=0.8),
                    orientation=msgs.Quaternion(x=0.0, y=0.0, z=0.7071, w=0.7071),
                ),
                covariance=[float(i) for i in range(36)],
            ),
            twist=msgs.TwistWithCovariance(
                twist=msgs.Twist(linear=msgs.Vector3(x=0.5), angular=msgs.Vector3(z=-0.2)),
                covariance=[0.0] * 36,
            ),
        ),
        "geometry_msgs/msg/Twist": msgs.Twist(
            linear=msgs.Vector3(x=0.5, y=-0.1), angular=msgs.Vector3(z=0.3)
        ),
        "geometry_msgs/msg/TwistStamped": msgs.TwistStamped(
            header=h, twist=msgs.Twist(linear=msgs.Vector3(x=0.5))
        ),
        "std_msgs/msg/Float64MultiArray": msgs.Float64MultiArray(
            layout=msgs.MultiArrayLayout(
                dim=[msgs.MultiArrayDimension(label="joints", size=3, stride=3)], data_offset=0
            ),
            data=[1.0, -2.0, 3.5],
        ),
        "std_msgs/msg/Float32MultiArray": msgs.Float32MultiArray(data=[0.5, -1.25]),
        "std_msgs/msg/String": msgs.String(data='{"seed": 3}'),
        "std_msgs/msg/Bool": msgs.Bool(data=True),
        "rmw_dds_common/msg/ParticipantEntitiesInfo": msgs.ParticipantEntitiesInfo(
            gid=msgs.Gid(data=list(range(16))),
            node_entities_info_seq=[
                msgs.NodeEntitiesInfo(
                    node_namespace="/",
                    node_name="sim_bridge",
                    reader_gid_seq=[msgs.Gid(data=[1] * 16)],
                    writer_gid_seq=[msgs.Gid(data=[2] * 16), msgs.Gid(data=[3] * 16)],
                )
            ],
        ),
        "trajectory_msgs/msg/JointTrajectory": msgs.JointTrajectory(
            header=h,
            joint_names=["leg_left_1_joint", "leg_left_4_joint"],
            points=[
                msgs.JointTrajectoryPoint(
                    positions=[0.1, 1.25],
                    velocities=[0.0, -0.5],
                    time_from_start=msgs.Duration(sec=0, nanosec=20_000_000),
                ),
                msgs.JointTrajectoryPoint(
                    positions=[0.2, 1.0],
                    accelerations=[1.0, 2.0],
                    effort=[3.0, -4.0],
                    time_from_start=msgs.Duration(sec=1, nanosec=5),
                ),
            ],
        ),
        "trajectory_msgs/msg/JointTrajectoryPoint": msgs.JointTrajectoryPoint(),
        "rcl_interfaces/msg/Log": msgs.Log(
            stamp=msgs.Time(sec=1, nanosec=2),
            level=30,
            name="sim_bridge",
            msg="hello",
            file="f.py",
            function="g",
            line=7,
        ),
    }


def cmd_golden(a: argparse.Namespace) -> int:
    out: Path = a.outdir
    out.mkdir(parents=True, exist_ok=True)
    for type_name, m in golden_messages().items():
        stem = type_name.replace("/msg/", "__").replace("/", "__")
        (out / f"{stem}.cdr").write_bytes(m.serialize())
        (out / f"{stem}.json").write_text(json.dumps(to_jsonable(m), indent=1) + "\n")
    print(f"wrote {len(golden_messages())} messages to {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim_bridge_tool",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--domain", type=int, default=None, help="default $ROS_DOMAIN_ID or 0")
    sub = p.add_subparsers(dest="cmd", required=True)

    e = sub.add_parser("echo", help="print messages as JSON lines")
    e.add_argument("topic")
    e.add_argument("--type", default=None, help="ROS type, e.g. sensor_msgs/msg/JointState")
    e.add_argument("--count", type=int, default=1, help="stop after N messages (0: no limit)")
    e.add_argument("--timeout", type=float, default=5.0)
    e.add_argument("--reliable", action="store_true", help="reliable reader (default best effort)")
    e.set_defaults(func=cmd_echo)

    j = sub.add_parser("pub-joint-commands", help="publish one JointState command by name")
    j.add_argument("--names", required=True, help="comma-separated joint names")
    j.add_argument("--positions", required=True, help="comma-separated targets (rad)")
    j.add_argument("--stamp-ns", type=int, default=0)
    j.add_argument("--topic", default="/joint_commands")
    j.add_argument("--repeat", type=int, default=1)
    j.add_argument("--interval", type=float, default=0.02)
    j.add_argument("--wait", type=float, default=5.0, help="wait up to S for a subscriber")
    j.set_defaults(func=cmd_pub_joint_commands)

    r = sub.add_parser("respond", help="toy lockstep controller (answers /joint_states)")
    r.add_argument("--duration", type=float, default=10.0)
    r.add_argument("--sine-joint", default=None)
    r.add_argument("--amplitude", type=float, default=0.2)
    r.add_argument("--frequency", type=float, default=1.0)
    r.set_defaults(func=cmd_respond)

    n = sub.add_parser("nodes", help="list ROS nodes on ros_discovery_info")
    n.add_argument("--wait", type=float, default=1.5)
    n.set_defaults(func=cmd_nodes)

    g = sub.add_parser("golden", help="write reference CDR payloads (with encapsulation header)")
    g.add_argument("outdir", type=Path)
    g.set_defaults(func=cmd_golden)
    return p


def main(argv: list[str] | None = None) -> int:
    a = build_parser().parse_args(argv)
    return int(a.func(a))


if __name__ == "__main__":
    sys.exit(main())
