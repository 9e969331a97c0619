"""Robot interface profiles: the topics, frames and command types the bridge speaks (issue 17.5).

A profile is data: topic renames, the frame the IMU reports in (and that frame's rotation in
base_link), and the position controllers that take JointTrajectory commands. Pure functions
turn the bridge's messages into a profile's and a JointTrajectory into the bridge's command.

* `default`: our stand-in's topics (DESIGN §4): `/imu/data` in base_link, `/joint_commands`.
* `pal`: what a PAL REEM-C speaks (DESIGN §10; shared/reference/reemc_facts.md): the IMU on
  `/base_imu` in `imu_link`, which the URDF mounts on base_link with rpy (π, 0, 0) (as PAL's
  simulation reports it, so a node's mount transform is exercised); the legs through
  `/left_leg_controller/command` and `/right_leg_controller/command`
  (`trajectory_msgs/JointTrajectory`, six joints each), besides `/joint_commands`.
  `/joint_states` and the ankle F/T topics and frames are the same as ours.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_bridge import msgs
from sim_bridge.sim import CommandRejected
from sim_bridge.variant import Variant


@dataclass(frozen=True)
class Controller:
    """A JointTrajectoryController: its name and the joints it owns (by name prefix)."""

    name: str
    joint_prefix: str

    @property
    def topic(self) -> str:
        return f"/{self.name}/command"  # ros_control's command topic


@dataclass(frozen=True)
class Profile:
    name: str
    #: Topics field -> ROS name, applied before the user's --remap
    topics: tuple[tuple[str, str], ...] = ()
    imu_frame_id: str = "base_link"
    #: the IMU frame's rotation in base_link (URDF joint rpy, degrees)
    imu_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    controllers: tuple[Controller, ...] = ()

    def remap_rules(self) -> list[str]:
        return [f"{k}:={v}" for k, v in self.topics]

    def controller_joints(self, joint_names: Sequence[str]) -> dict[str, tuple[str, ...]]:
        """Command topic -> the model's joints that controller owns (from the MJCF's names)."""
        out = {}
        for c in self.controllers:
            joints = tuple(j for j in joint_names if j.startswith(c.joint_prefix))
            if not joints:
                raise ValueError(f"profile {self.name}: {c.name} owns no joint of the model")
            out[c.topic] = joints
        return out


PROFILES: dict[str, Profile] = {
    "default": Profile("default"),
    "pal": Profile(
        "pal",
        topics=(("imu", "/base_imu"),),
        imu_frame_id="imu_link",
        imu_rpy_deg=(180.0, 0.0, 0.0),
        controllers=(
            Controller("left_leg_controller", "leg_left_"),
            Controller("right_leg_controller", "leg_right_"),
        ),
    ),
}


def get(name: str) -> Profile:
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; known: {sorted(PROFILES)}") from None


def imu_in_frame(imu: msgs.Imu, profile: Profile) -> msgs.Imu:
    """The base_link IMU message re-expressed in the profile's IMU frame: orientation of that
    frame in the world (q_base ⊗ q_mount), angular velocity and linear acceleration rotated into
    it (R_mount^T v), frame_id set. Covariances are diagonal and isotropic here, so unchanged.
    The rotation is `Variant.imu_reading`'s, the project's one IMU-mount transform."""
    if profile.imu_rpy_deg == (0.0, 0.0, 0.0):
        if imu.header.frame_id == profile.imu_frame_id:
            return imu
        return dataclasses.replace(
            imu, header=dataclasses.replace(imu.header, frame_id=profile.imu_frame_id)
        )
    o, w, a = imu.orientation, imu.angular_velocity, imu.linear_acceleration
    q, g, acc = Variant(imu_rpy_deg=profile.imu_rpy_deg).imu_reading(
        np.array([o.w, o.x, o.y, o.z]), np.array([w.x, w.y, w.z]), np.array([a.x, a.y, a.z])
    )
    return dataclasses.replace(
        imu,
        header=dataclasses.replace(imu.header, frame_id=profile.imu_frame_id),
        orientation=msgs.quat_from_wxyz(q),
        angular_velocity=msgs.vec3(g),
        linear_acceleration=msgs.vec3(acc),
    )


def trajectory_command(traj: msgs.JointTrajectory, joints: Sequence[str]) -> msgs.JointState:
    """A JointTrajectory as the bridge's command: the first point's positions by joint name.

    A position controller starts toward its first point at once; the node sends one point per
    tick, so later points are ignored. Raises CommandRejected (the tick's answer still counts)
    when there is no point, the point's positions do not match `joint_names`, or a joint is not
    this controller's (`joints`). Non-finite positions are refused by `Sim.set_targets_by_name`
    like a JointState's.
    """
    names = list(traj.joint_names)
    if not traj.points:
        raise CommandRejected("no_points", "JointTrajectory without points")
    p = traj.points[0]
    if len(p.positions) != len(names):
        raise CommandRejected(
            "length_mismatch",
            f"{len(p.positions)} positions for {len(names)} joint_names in the first point",
        )
    foreign = sorted(set(names) - set(joints))
    if foreign:
        raise CommandRejected("foreign_joint", f"{foreign} are not this controller's")
    return msgs.JointState(header=traj.header, name=names, position=[float(x) for x in p.positions])
