"""The project's topics, their ROS types and QoS, and where the repository's pieces live.

The types are the Cyclone twins in `sim_bridge.msgs` (one source of truth for the wire layout).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cyclonedds.idl import IdlStruct
from sim_bridge import msgs

#: repository root (reemc_tools/reemc_tools/topics.py -> repo)
ROOT = Path(__file__).resolve().parents[2]
WEIGHTS = ROOT / "weights"
TRAINED_POLICY = WEIGHTS / "reemc_walk_v2"
RANDOM_POLICY = WEIGHTS / "random_init"


@dataclass(frozen=True)
class TopicSpec:
    name: str
    ros_type: str  # "sensor_msgs/msg/JointState"
    sensor: bool  # best-effort "sensor data" QoS on the wire (else reliable)
    transient_local: bool = False

    @property
    def twin(self) -> type[IdlStruct]:
        return msgs.ROS_TYPES[self.ros_type]


KNOWN_TOPICS: dict[str, TopicSpec] = {
    t.name: t
    for t in (
        TopicSpec("/joint_states", "sensor_msgs/msg/JointState", True),
        TopicSpec("/imu/data", "sensor_msgs/msg/Imu", True),
        TopicSpec("/left_ankle_ft", "geometry_msgs/msg/WrenchStamped", True),
        TopicSpec("/right_ankle_ft", "geometry_msgs/msg/WrenchStamped", True),
        TopicSpec("/sim/ground_truth", "nav_msgs/msg/Odometry", True),
        TopicSpec("/clock", "rosgraph_msgs/msg/Clock", False),
        TopicSpec("/joint_commands", "sensor_msgs/msg/JointState", False),
        TopicSpec("/leg_position_controller/commands", "std_msgs/msg/Float64MultiArray", False),
        TopicSpec("/cmd_vel", "geometry_msgs/msg/Twist", False),
        TopicSpec("/cmd_vel_stamped", "geometry_msgs/msg/TwistStamped", False),
        TopicSpec("/policy/state", "std_msgs/msg/String", False),
        TopicSpec("/policy/observation", "std_msgs/msg/Float32MultiArray", False),
        TopicSpec("/policy/action", "std_msgs/msg/Float32MultiArray", False),
        TopicSpec("/policy/operator", "std_msgs/msg/String", False),
        TopicSpec("/policy/estop", "std_msgs/msg/Bool", False),  # the PAL profile's e-stop input
        TopicSpec("/sim/reset", "std_msgs/msg/String", False),
        # latched by the bridge: the robot variant a run played (sim_bridge/variant.py), JSON
        TopicSpec("/sim/variant", "std_msgs/msg/String", False, transient_local=True),
        TopicSpec("/rosout", "rcl_interfaces/msg/Log", False, transient_local=True),
    )
}

#: what `bag record` records without a topic list (everything the project publishes)
DEFAULT_RECORD = [n for n in KNOWN_TOPICS if n not in ("/rosout",)]
#: the sensor stream a node needs to be replayed (bag play into policy_node)
SENSOR_TOPICS = ["/joint_states", "/imu/data", "/cmd_vel", "/sim/ground_truth"]


def ros_type_of_dds(dds_type: str) -> str | None:
    """'sensor_msgs::msg::dds_::JointState_' -> 'sensor_msgs/msg/JointState' (known twins)."""
    for ros, twin in msgs.ROS_TYPES.items():
        if twin.__idl_typename__.replace(".", "::") == dds_type:
            return ros
    return None


def default_policy() -> Path:
    """weights/reemc_walk_v2 (the shipped policy) if it was exported, else the random policy."""
    if (TRAINED_POLICY / "policy.json").exists():
        return TRAINED_POLICY
    return RANDOM_POLICY


def is_trained(policy_dir: Path) -> bool:
    """Whether a policy folder holds a trained policy (its provenance says so)."""
    prov = policy_dir / "provenance.json"
    if not prov.exists():
        return False
    steps = json.loads(prov.read_text()).get("env_steps") or 0
    return isinstance(steps, int | float) and steps > 0


def load_contract(policy_dir: Path) -> dict[str, Any]:
    return json.loads((Path(policy_dir) / "policy.json").read_text())


def command_ranges(policy_dir: Path) -> tuple[list[float], list[float]]:
    """(lower, upper) of (vx, vy, yaw_rate) from the contract."""
    c = load_contract(policy_dir)["commands"]
    return [float(v) for v in c["lower"]], [float(v) for v in c["upper"]]
