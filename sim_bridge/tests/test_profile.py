"""Robot interface profiles (issue 17.5): PAL's IMU frame, its trajectory controllers."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sim_bridge import msgs
from sim_bridge import profile as profiles
from sim_bridge.bridge import Bridge, BridgeOptions, Topics, snapshot_to_messages
from sim_bridge.sim import CommandRejected, Sim

PAL = profiles.get("pal")
T = 20_000_000
LEFT = "/left_leg_controller/command"
RIGHT = "/right_leg_controller/command"


def imu(q_wxyz, gyro, acc) -> msgs.Imu:
    return msgs.Imu(
        header=msgs.Header(frame_id="base_link"),
        orientation=msgs.quat_from_wxyz(q_wxyz),
        angular_velocity=msgs.vec3(gyro),
        linear_acceleration=msgs.vec3(acc),
    )


def test_pal_imu_is_reported_in_the_flipped_imu_link():
    m = profiles.imu_in_frame(imu((1, 0, 0, 0), (0.1, 0.2, 0.3), (0.0, 0.5, 9.81)), PAL)
    assert m.header.frame_id == "imu_link"
    w, a, o = m.angular_velocity, m.linear_acceleration, m.orientation
    np.testing.assert_allclose([w.x, w.y, w.z], [0.1, -0.2, -0.3], atol=1e-12)
    np.testing.assert_allclose([a.x, a.y, a.z], [0.0, -0.5, -9.81], atol=1e-12)
    # imu_link in the world = base ⊗ Rx(pi)
    np.testing.assert_allclose([o.w, o.x, o.y, o.z], [0.0, 1.0, 0.0, 0.0], atol=1e-12)


def test_undoing_the_mount_gives_back_the_base_frame():
    """What a node with `imu mount rpy (pi, 0, 0)` computes: q_imu ⊗ q_mount⁻¹, R_mount v."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    g, a = rng.normal(size=3), rng.normal(size=3)
    m = profiles.imu_in_frame(imu(q, g, a), PAL)
    o = m.orientation
    q_mount_inv = np.array([0.0, -1.0, 0.0, 0.0])
    back = np.empty(4)
    mujoco.mju_mulQuat(back, np.array([o.w, o.x, o.y, o.z]), q_mount_inv)
    assert abs(abs(float(back @ q)) - 1.0) < 1e-12  # the same rotation (up to sign)
    flip = np.diag([1.0, -1.0, -1.0])
    w, acc = m.angular_velocity, m.linear_acceleration
    np.testing.assert_allclose(flip @ [w.x, w.y, w.z], g, atol=1e-12)
    np.testing.assert_allclose(flip @ [acc.x, acc.y, acc.z], a, atol=1e-12)


def test_default_profile_changes_nothing_and_pal_renames_only_the_imu():
    m = imu((1, 0, 0, 0), (0.1, 0.2, 0.3), (0, 0, 9.81))
    assert profiles.imu_in_frame(m, profiles.get("default")) is m
    t = Topics().remap(PAL.remap_rules())
    assert t.imu == "/base_imu"
    assert (t.joint_states, t.left_ft, t.right_ft) == (
        "/joint_states",
        "/left_ankle_ft",
        "/right_ankle_ft",
    )
    with pytest.raises(ValueError, match="known"):
        profiles.get("ros1")


def test_standing_robot_in_imu_link_feels_gravity_downwards():
    sim = Sim()
    sim.reset(seed=0)
    for _ in range(25):  # settle on the default pose
        sim.step_control_period()
    snap = sim.read_sensors()
    m = snapshot_to_messages(snap)
    assert m.left_ft.header.frame_id == "left_sole_link"
    assert m.right_ft.header.frame_id == "right_sole_link"
    pal = profiles.imu_in_frame(m.imu, PAL)
    assert pal.linear_acceleration.z == pytest.approx(-m.imu.linear_acceleration.z)
    assert pal.linear_acceleration.z < -9.0  # the gravity reaction points along -z of imu_link


def test_controllers_own_the_legs_by_name_and_cover_all_joints():
    sim = Sim()
    ctl = PAL.controller_joints(sim.joint_names)
    assert list(ctl) == [LEFT, RIGHT]
    assert all(len(j) == 6 for j in ctl.values())
    assert sorted(ctl[LEFT] + ctl[RIGHT]) == sorted(sim.joint_names)
    assert all("_left_" in j for j in ctl[LEFT])


def traj(t_ns: int, names, positions, points: int = 1) -> msgs.JointTrajectory:
    return msgs.JointTrajectory(
        header=msgs.Header(stamp=msgs.time_from_ns(t_ns)),
        joint_names=list(names),
        points=[
            msgs.JointTrajectoryPoint(
                positions=[float(p) + i for p in positions],
                time_from_start=msgs.Duration(nanosec=T),
            )
            for i in range(points)
        ],
    )


def test_trajectory_command_takes_the_first_point_by_name():
    names = ["leg_left_4_joint", "leg_left_1_joint"]
    js = profiles.trajectory_command(traj(T, names, [1.0, 0.1], points=3), names)
    assert js.name == names
    assert js.position == [1.0, 0.1]
    assert js.header.stamp == msgs.time_from_ns(T)
    with pytest.raises(CommandRejected, match="no_points"):
        profiles.trajectory_command(traj(T, names, [], points=0), names)
    with pytest.raises(CommandRejected, match="length_mismatch"):
        profiles.trajectory_command(traj(T, names, [1.0]), names)
    with pytest.raises(CommandRejected, match="foreign_joint"):
        profiles.trajectory_command(traj(T, names, [1.0, 0.1]), names[:1])


class TrajIO:
    """A FakeIO for the PAL profile: answers each tick with one JointTrajectory per controller,
    the right one only on the second call, so a tick must wait for both."""

    topics = Topics()

    def __init__(self, sim: Sim, nan_at: int = -1) -> None:
        self.trajectory_joints = PAL.controller_joints(sim.joint_names)
        self.default = dict(zip(sim.joint_names, sim.default_pose.tolist(), strict=True))
        self.published: list[int] = []
        self.nan_at = nan_at
        self.calls = 0

    def publish(self, m, clock=True, ground_truth=True, sensors=True) -> None:
        self.published.append(msgs.ns_from_time(m.joint_states.header.stamp))

    def take_resets(self):
        return []

    def target(self, j: str, k: int) -> float:
        return self.default[j] + (0.1 if j.endswith("_4_joint") else 0.0) * min(k, 10) / 10

    def take_all_commands(self, timeout_s=0.0):
        self.calls += 1
        t = self.published[-1]
        k = t // T
        out = []
        for topic, joints in self.trajectory_joints.items():
            if topic == RIGHT and self.calls % 2:
                continue
            pos = [self.target(j, k) for j in joints]
            if k == self.nan_at and topic == LEFT:
                pos[0] = math.nan
            out.append((topic, traj(t, joints, pos)))
        return out


def test_lockstep_tick_waits_for_every_controller_and_applies_both():
    sim = Sim()
    io = TrajIO(sim, nan_at=7)
    b = Bridge(sim, io, BridgeOptions(lockstep=True, lockstep_timeout_s=0.5))
    stats = b.run_lockstep(max_ticks=12)
    assert stats.lockstep_timeouts == 0
    assert stats.commands_rejected == {"non_finite": 1}, stats.commands_rejected
    assert stats.commands_accepted == 2 * 12 - 1
    for j, i in zip(sim.joint_names, range(12), strict=True):
        assert sim.targets[i] == pytest.approx(io.target(j, 11)), j
