"""The two model files: reemc.xml (leg collisions, the stand-in from issue 33 on) and
reemc_feet_only.xml (what v1 and v2 were trained on). Same robot, different contacts."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sim_bridge.model import (
    FEET_ONLY_PATH,
    MODEL_PATH,
    STAND_KEY,
    load_model,
    model_sha256,
    self_pairs,
)

#: the sha256 that reemc_walk_v1's and v2's contracts name: the file must never change
FEET_ONLY_SHA256 = "d23cb8e73cd1ed473c9ea764bf9759d8c1d09951ceac750ca3bcc87f76f354c5"

SAME = (
    "body_parentid",
    "body_pos",
    "body_quat",
    "body_mass",
    "body_ipos",
    "body_iquat",
    "body_inertia",
    "jnt_type",
    "jnt_axis",
    "jnt_range",
    "dof_damping",
    "dof_armature",
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_ctrlrange",
    "actuator_forcerange",
    "site_pos",
    "site_bodyid",
    "key_qpos",
    "key_ctrl",
)


def test_feet_only_file_is_the_one_v1_and_v2_name():
    assert model_sha256(FEET_ONLY_PATH) == FEET_ONLY_SHA256
    assert model_sha256(MODEL_PATH) != FEET_ONLY_SHA256


@pytest.mark.parametrize("field", SAME)
def test_both_files_are_the_same_robot(field):
    """Kinematics, inertias, drives, sites and the stand pose are equal: the node's IMU check
    and every posture mean the same in both; only the contacts differ."""
    a, b = load_model(MODEL_PATH), load_model(FEET_ONLY_PATH)
    np.testing.assert_array_equal(getattr(a, field), getattr(b, field))


def test_leg_pairs_and_floor_pairs():
    m = load_model()
    names = sorted(n for n, _, _ in self_pairs(m))
    assert names == [
        "self_foot_foot",
        "self_knee_knee",
        "self_lfoot_rshank",
        "self_rfoot_lshank",
        "self_shank_shank",
        "self_thigh_thigh",
    ]
    geom = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g)  # noqa: E731
    for _, g1, g2 in self_pairs(m):  # each pair joins the left leg with the right one
        assert {geom(g1).split("_")[0], geom(g2).split("_")[0]} == {"left", "right"}
    assert self_pairs(load_model(FEET_ONLY_PATH)) == []
    # at the stand pose nothing touches but the soles on the floor
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY))
    mujoco.mj_forward(m, d)
    for _, g1, g2 in self_pairs(m):
        assert mujoco.mj_geomDistance(m, d, g1, g2, 1.0, None) >= 0.025


def _hips_inward(path) -> tuple[float, mujoco.MjModel, mujoco.MjData]:
    """Held in the air, gravity off, both hips rolled inward to their limits for 1 s: how far
    apart the shanks end up (m, negative: through each other)."""
    m = load_model(path)
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY))
    d.qpos[2] = 1.5
    for side, sign in (("left", -1), ("right", 1)):
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"leg_{side}_2_joint")
        lo, hi = m.actuator_ctrlrange[a]
        d.ctrl[a] = lo if sign < 0 else hi
    # the base stays put (welded in the air by zeroing its velocity each step)
    for _ in range(200):
        mujoco.mj_step(m, d)
        d.qvel[:6] = 0.0
    ref = load_model(MODEL_PATH)  # measure on the collision primitives either way
    rd = mujoco.MjData(ref)
    rd.qpos[:] = d.qpos
    mujoco.mj_kinematics(ref, rd)
    dist = min(mujoco.mj_geomDistance(ref, rd, g1, g2, 1.0, None) for _, g1, g2 in self_pairs(ref))
    return dist, m, d


def test_legs_cannot_pass_through_each_other():
    through, _, _ = _hips_inward(FEET_ONLY_PATH)
    assert through < -0.02  # the old model lets the legs overlap by centimetres
    stopped, m, d = _hips_inward(MODEL_PATH)
    assert stopped > -0.005  # the new one stops them where they touch (soft contact: mm)
    pair_names = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_PAIR, p) for p in range(m.npair)}
    assert pair_names  # and the contact sensors saw it
    found = sum(
        d.sensordata[m.sensor_adr[s]]
        for s in range(m.nsensor)
        if (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, s) or "").startswith("self_")
    )
    assert found >= 1
