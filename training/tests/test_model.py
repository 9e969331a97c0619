"""The MJCF against the REEM-C facts (shared/reference/reemc_facts.md)."""

from __future__ import annotations

import math

import mujoco
import numpy as np
from sim_bridge.model import FEET_ONLY_PATH, load_model

from reemc_train.robot import Robot

DEG = math.pi / 180
# (joint, left range deg, right range deg) from reemc_facts.md "Limits"
LIMITS = {
    1: ((-45, 30), (-30, 45)),
    2: ((-15, 30), (-30, 15)),
    3: ((-100, 45), (-100, 45)),
    4: ((0, 150), (0, 150)),
    5: ((-75, 45), (-75, 45)),
    6: ((-30, 15), (-15, 30)),
}


def test_joint_names_and_order(robot: Robot) -> None:
    expect = [f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)]
    assert list(robot.joint_names) == expect


def test_joint_limits_match_facts(robot: Robot) -> None:
    for k, name in enumerate(robot.joint_names):
        side = 0 if "left" in name else 1
        lo, hi = LIMITS[int(name.split("_")[2])][side]
        assert abs(robot.lower[k] - lo * DEG) < 1e-5, name
        assert abs(robot.upper[k] - hi * DEG) < 1e-5, name
        # the servo may never be asked beyond the joint
        m = robot.model
        assert np.allclose(m.actuator_ctrlrange[k], [robot.lower[k], robot.upper[k]])


def test_total_mass(robot: Robot) -> None:
    # pal_mjlab's REEM-C: 81.17 kg (legs 25.18 + base with lumped upper body 56.00)
    assert abs(robot.mass - 81.17) < 0.05
    legs = sum(
        robot.model.body_mass[
            mujoco.mj_name2id(robot.model, mujoco.mjtObj.mjOBJ_BODY, f"leg_{s}_{i}_link")
        ]
        for s in ("left", "right")
        for i in range(1, 7)
    )
    assert abs(legs - 25.18) < 0.05


def _fk(robot: Robot, legs: np.ndarray) -> mujoco.MjData:
    m = robot.model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.init_qpos
    d.qpos[robot.qpos_adr] = legs
    mujoco.mj_kinematics(m, d)
    return d


def test_leg_lengths(robot: Robot) -> None:
    d = _fk(robot, np.zeros(12))
    m = robot.model

    def pos(body: str) -> np.ndarray:
        return d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)]

    for s, y in (("left", 0.075), ("right", -0.075)):
        hip, knee, ankle = pos(f"leg_{s}_3_link"), pos(f"leg_{s}_4_link"), pos(f"leg_{s}_5_link")
        assert np.allclose(hip - d.qpos[:3], [0, y, -0.14353], atol=1e-6)
        assert abs(np.linalg.norm(knee - hip) - 0.3) < 1e-6
        assert abs(np.linalg.norm(ankle - knee) - 0.3) < 1e-6
        sole = d.site(f"{s}_sole").xpos
        # straight legs: the sole is 0.86053 m below base_link, its frame level with the world
        assert abs((d.qpos[2] - sole[2]) - 0.86053) < 1e-5
        assert np.allclose(d.site(f"{s}_sole").xmat.reshape(3, 3), np.eye(3), atol=1e-6)


def test_joint_axes_and_signs(robot: Robot) -> None:
    """Hip pitch negative swings the foot forward; knee positive bends it back."""
    base = _fk(robot, np.zeros(12)).site("left_sole").xpos.copy()
    q = np.zeros(12)
    q[2] = -0.3
    assert _fk(robot, q).site("left_sole").xpos[0] > base[0] + 0.2
    q = np.zeros(12)
    q[3] = 0.5
    assert _fk(robot, q).site("left_sole").xpos[0] < base[0] - 0.1
    q = np.zeros(12)
    q[1] = 0.2  # left hip roll positive: outward
    assert _fk(robot, q).site("left_sole").xpos[1] > base[1] + 0.1


def test_keyframe_base_height_and_standing(robot: Robot) -> None:
    m = robot.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mujoco.mj_forward(m, d)
    assert abs(d.qpos[2] - 0.80) < 1e-9
    for s in ("left", "right"):
        assert abs(d.site(f"{s}_sole").xpos[2]) < 1e-4  # soles flat on the floor
    for _ in range(400):  # 2 s holding the default pose
        mujoco.mj_step(m, d)
    assert abs(d.qpos[2] - 0.80) < 0.01
    weight = robot.mass * 9.81
    fz = -(d.sensor("left_foot_force").data[2] + d.sensor("right_foot_force").data[2])
    assert abs(fz - weight) < 0.05 * weight


def test_left_right_symmetry(robot: Robot) -> None:
    m = robot.model
    for i in range(1, 7):
        bl = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"leg_left_{i}_link")
        br = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"leg_right_{i}_link")
        assert m.body_mass[bl] == m.body_mass[br]
        assert np.allclose(m.body_inertia[bl], m.body_inertia[br], rtol=1e-6)
    d = _fk(robot, robot.default_q)
    for i in range(1, 7):
        pl = d.body(f"leg_left_{i}_link").xipos
        pr = d.body(f"leg_right_{i}_link").xipos
        assert np.allclose(pl * [1, -1, 1], pr, atol=1e-6), i  # mirror image in y
    # mirrored joint limits: roll and yaw swap sign, pitch joints equal
    L, R = robot.lower, robot.upper
    for i in (0, 1, 5):
        assert abs(L[i] + R[i + 6]) < 1e-6 and abs(R[i] + L[i + 6]) < 1e-6
    for i in (2, 3, 4):
        assert L[i] == L[i + 6] and R[i] == R[i + 6]


def test_only_explicit_pairs_collide(robot: Robot) -> None:
    """Every contact is an explicit pair (MJX's static sizes): the feet with the floor, and
    since issue 33 the legs with each other and the body with the floor. The model v1 and v2
    trained on has the foot-floor pairs alone."""

    def pair_geoms(m: mujoco.MjModel) -> set[str]:
        return {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in m.pair_geom1} | {
            mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in m.pair_geom2
        }

    m = robot.model
    assert np.all(m.geom_contype == 0) and np.all(m.geom_conaffinity == 0)
    legs = {
        f"{side}_{part}"
        for side in ("left", "right")
        for part in ("foot", "shank", "knee", "thigh")
    }
    assert pair_geoms(m) == legs | {"floor", "base", "torso"}
    old = load_model(FEET_ONLY_PATH)
    assert np.all(old.geom_contype == 0) and np.all(old.geom_conaffinity == 0)
    assert pair_geoms(old) == {"left_foot", "right_foot", "floor"}
