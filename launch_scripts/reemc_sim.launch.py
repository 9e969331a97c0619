"""ROS 2 (Jazzy) launch file: the MuJoCo bridge and the policy node, as `launch_scripts/demo` runs
them (without the scripted /cmd_vel: drive with teleop_twist_keyboard or `launch_scripts/teleop`).

    ros2 launch launch_scripts/reemc_sim.launch.py                      # real time
    ros2 launch launch_scripts/reemc_sim.launch.py lockstep:=true       # deterministic
    ros2 launch launch_scripts/reemc_sim.launch.py policy:=weights/random_init viewer:=true
    ros2 launch launch_scripts/reemc_sim.launch.py profile:=pal     # PAL REEM-C's interfaces

`profile:=pal` runs both sides on a PAL REEM-C's interfaces: the bridge with `--profile pal`
(IMU on /base_imu in the flipped imu_link frame, legs through /left_leg_controller/command and
/right_leg_controller/command) and the node with policy_node/config/reemc_pal.yaml (passed as
`--ros-args --params-file`, as a ROS launch would), the setup docs/DEPLOYING.md describes.

Needs the repository set up (`launch_scripts/demo` does it once: .venv + cargo build). Both
processes are plain executables, not ament packages, hence ExecuteProcess. They keep DDS on
loopback unless ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET; a ROS 2 graph on the same host sees them
with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the same ROS_DOMAIN_ID.
"""

import os

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _default_policy() -> str:
    trained = os.path.join(REPO, "weights", "reemc_walk_v2")
    if os.path.exists(os.path.join(trained, "policy.json")):
        return trained
    return os.path.join(REPO, "weights", "random_init")


def _processes(context, *args, **kwargs):
    policy = LaunchConfiguration("policy").perform(context)
    lockstep = LaunchConfiguration("lockstep").perform(context).lower() == "true"
    viewer = LaunchConfiguration("viewer").perform(context).lower() == "true"
    seed = LaunchConfiguration("seed").perform(context)
    profile = LaunchConfiguration("profile").perform(context)
    python = os.path.join(REPO, ".venv", "bin", "python")
    node_bin = os.path.join(REPO, "target", "release", "policy_node")

    bridge_cmd = [python, "-m", "sim_bridge.cli", "--policy", policy, "--seed", seed]
    bridge_cmd += ["--profile", profile]
    if lockstep:
        bridge_cmd += ["--lockstep", "--wait-for-peer", "30"]
    if viewer:
        bridge_cmd.append("--viewer")
    node_cmd = [
        node_bin,
        "--policy-dir",
        policy,
        "--mode",
        "lockstep" if lockstep else "realtime",
        "-p",
        "base_height_topic=/sim/ground_truth",
    ]
    if profile == "pal":
        pal = os.path.join(REPO, "policy_node", "config", "reemc_pal.yaml")
        # the file's own start (slow ramp, wait for the operator's `walk`) is kept
        node_cmd += ["--ros-args", "--params-file", pal]
    env = {"ROS_DISTRO": os.environ.get("ROS_DISTRO", "jazzy")}
    return [
        ExecuteProcess(cmd=bridge_cmd, name="sim_bridge", output="screen", additional_env=env),
        ExecuteProcess(cmd=node_cmd, name="policy_node", output="screen", additional_env=env),
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "policy", default_value=_default_policy(), description="weights/<policy> folder"
            ),
            DeclareLaunchArgument(
                "lockstep",
                default_value="false",
                description="deterministic lockstep instead of real time",
            ),
            DeclareLaunchArgument(
                "viewer", default_value="false", description="MuJoCo viewer (needs a display)"
            ),
            DeclareLaunchArgument("seed", default_value="0"),
            DeclareLaunchArgument(
                "profile",
                default_value="default",
                description="robot interfaces: default (our stand-in's topics) or pal (REEM-C's)",
            ),
            OpaqueFunction(function=_processes),
        ]
    )
