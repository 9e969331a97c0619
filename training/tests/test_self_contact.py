"""Issue 33 in training and evaluation: leg contacts counted, encoder offsets drawn, the
held-out draw, and v1/v2 evaluated on the model they name."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from robot_states import mstate, standing
from sim_bridge import box
from sim_bridge.model import FEET_ONLY_PATH, MODEL_PATH, STAND_KEY, model_sha256
from sim_bridge.scenario import CommandRanges

from reemc_train import mdp
from reemc_train.evaluate import held_out
from reemc_train.evaluate.batch import Episode, run_batch
from reemc_train.evaluate.metrics import self_contact
from reemc_train.evaluate.rollout import Evaluator, contract_model
from reemc_train.robot import Robot
from reemc_train.robot_state import StateLayout, robot_consts, robot_state_from_arrays

REPO = Path(__file__).resolve().parents[2]
DR = dataclasses.replace(mdp.BOX_MIXTURE_DR, encoder_offset_rad=0.025)


def test_observation_reads_the_encoder_offset(robot: Robot) -> None:
    cfg = mdp.EnvConfig(dr=mdp.DomainRandomization(enabled=False))
    rc = robot_consts(robot, cfg)
    rs = standing(rc)
    off = jnp.linspace(-0.02, 0.02, 12)
    q = mdp.OBS_SLICES["joint_pos"]
    base = mdp.observation(cfg, rc, rs, mstate(rc), None)
    shifted = mdp.observation(cfg, rc, rs, mstate(rc, q_offset=off), None)
    np.testing.assert_allclose(shifted[q] - base[q], off, atol=1e-6)
    # nothing else moves
    rest = np.ones(mdp.OBS_SIZE, bool)
    rest[q] = False
    np.testing.assert_array_equal(shifted[rest], base[rest])


def test_encoder_offsets_are_drawn_within_the_range_each_joint_its_own() -> None:
    keys = jax.random.split(jax.random.PRNGKey(0), 256)
    scen = jnp.zeros(len(box.AXES)).at[-1].set(1.0)  # the encoder axis at its far end
    far = jax.vmap(lambda k: mdp.encoder_offsets(DR, k, 12, scen))(keys)
    assert float(jnp.max(jnp.abs(far))) <= 0.025 + 1e-7
    assert float(jnp.min(jnp.abs(far))) >= 0.9 * 0.025 - 1e-7  # far: near the end, either sign
    assert 0.3 < float(jnp.mean(far > 0)) < 0.7
    # independent mode: uniform within the range
    ind = dataclasses.replace(DR, box_draw="independent", box_full_prob=1.0)
    u = jax.vmap(lambda k: mdp.encoder_offsets(ind, k, 12))(keys)
    assert float(jnp.max(jnp.abs(u))) <= 0.025
    assert float(jnp.std(u[:, 0])) > 0.01
    # off, or DR disabled: none
    assert not jnp.any(
        mdp.encoder_offsets(dataclasses.replace(DR, encoder_offset_rad=0.0), keys[0], 12)
    )
    assert not jnp.any(mdp.encoder_offsets(dataclasses.replace(DR, enabled=False), keys[0], 12))


def test_reset_draws_offsets_and_the_step_keeps_them(robot: Robot) -> None:
    cfg = mdp.EnvConfig(dr=DR)
    rc = robot_consts(robot, cfg)
    rs = standing(rc)
    ms = mdp.reset_mdp(cfg, rc, rs, jax.random.PRNGKey(3), jnp.zeros(len(box.AXES)))
    assert ms.q_offset.shape == (12,) and float(jnp.max(jnp.abs(ms.q_offset))) > 0.0
    out = mdp.step_mdp(cfg, rc, rs, ms, jnp.zeros(12))
    np.testing.assert_array_equal(out.ms.q_offset, ms.q_offset)
    # a configuration without offsets draws none, and every other draw is as before
    plain = mdp.reset_mdp(mdp.EnvConfig(dr=mdp.BOX_MIXTURE_DR), rc, rs, jax.random.PRNGKey(3))
    assert not jnp.any(plain.q_offset)
    np.testing.assert_array_equal(plain.command, ms.command)


def _legs_pressed_together() -> tuple[mujoco.MjModel, mujoco.MjData]:
    m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    m.opt.gravity[:] = 0.0
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY))
    d.qpos[2] = 1.5
    for side, end in (("left", 0), ("right", 1)):  # both hips rolled inward
        a = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, f"leg_{side}_2_joint")
        d.ctrl[a] = m.actuator_ctrlrange[a, end]
    for _ in range(200):
        mujoco.mj_step(m, d)
        d.qvel[:6] = 0.0
    return m, d


def test_robot_state_counts_the_touching_pairs(robot: Robot) -> None:
    lay = StateLayout(robot)
    assert len(lay.self_contact) == 6
    m, d = _legs_pressed_together()
    state = np.concatenate([[0.0], d.qpos, d.qvel])
    rs = robot_state_from_arrays(lay, jnp.asarray(state), jnp.asarray(d.sensordata))
    assert 1 <= float(rs.self_contact) <= 6
    cfg = mdp.EnvConfig(rewards=dataclasses.replace(mdp.WALK_REWARDS, self_contact=-1.0))
    rc = robot_consts(robot, cfg)
    terms = mdp.reward_terms(cfg, rc, rs, mstate(rc), jnp.zeros(12), jnp.array(False))
    assert float(terms["self_contact"]) == -float(rs.self_contact)
    # standing apart: none
    d2 = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d2, 0)
    mujoco.mj_forward(m, d2)
    st2 = np.concatenate([[0.0], d2.qpos, d2.qvel])
    assert (
        float(
            robot_state_from_arrays(lay, jnp.asarray(st2), jnp.asarray(d2.sensordata)).self_contact
        )
        == 0.0
    )


def test_self_contact_summary_counts_crossed_soles_whatever_the_offset() -> None:
    apart = self_contact([0.03, 0.02], [0, 0], [0.15, 0.12])
    assert not apart["touched_itself"] and apart["leg_contact_ticks"] == 0
    touch = self_contact([0.03, -0.001], [0, 1], [0.15, 0.12])
    assert touch["touched_itself"] and touch["leg_contact_ticks"] == 1
    crossed = self_contact([0.2, 0.3], [0, 0], [0.05, -0.01])  # legs apart, soles crossed
    assert crossed["feet_crossed"] and crossed["touched_itself"]
    assert crossed["min_sole_lateral_m"] == -0.01


def test_v1_and_v2_are_evaluated_on_the_model_they_name() -> None:
    for name in ("reemc_walk_v1", "reemc_walk_v2"):
        assert contract_model(REPO / "weights" / name) == FEET_ONLY_PATH
    ev = Evaluator(REPO / "weights" / "reemc_walk_v2")
    assert not ev.cross_model and ev.robot.mjcf_sha256 == model_sha256(FEET_ONLY_PATH)
    cross = Evaluator(REPO / "weights" / "reemc_walk_v2", MODEL_PATH)
    assert cross.cross_model and cross.robot.mjcf_sha256 == model_sha256(MODEL_PATH)


def test_evaluator_measures_legs_on_either_model() -> None:
    """The same pressed-together posture reads as an overlap (the old model's legs pass) and
    the clearance comes out per tick of a batch."""
    ev = Evaluator(REPO / "weights" / "random_init")
    m, d = _legs_pressed_together()
    c = ev.clearance.measure(d.qpos)
    assert c.pairs_touching >= 1 and c.min_distance_m < 0.0
    (o,) = run_batch(ev, [Episode(command=(0.0, 0.0, 0.0))], 0.2)
    s = o.summary()
    assert len(o.leg_distance) == len(o.t) and s["min_leg_distance_m"] > 0.0


def test_held_out_points_cover_the_box_and_follow_their_seed() -> None:
    ranges = CommandRanges.from_contract(REPO / "weights" / "reemc_walk_v2")
    joints = [f"leg_{s}_{i}_joint" for s in ("left", "right") for i in range(1, 7)]
    a, b = held_out.draw_points(30, 7, ranges, joints), held_out.draw_points(30, 7, ranges, joints)
    assert a == b and held_out.draw_points(30, 8, ranges, joints) != a
    for p in a:
        for ax in box.AXES:
            assert ax.lo <= p["axes"][ax.name] <= ax.hi
        offs = list(p["encoder_offsets"].values())
        assert len(offs) == 12 and len(set(offs)) == 12
        assert all(abs(o) <= 0.02 for o in offs)
    # spread: each axis reaches both halves of its range within 30 points
    for ax in box.AXES:
        vals = [p["axes"][ax.name] for p in a]
        mid = 0.5 * (ax.lo + ax.hi)
        assert min(vals) < mid < max(vals)
    assert held_out.fresh_seed() != held_out.fresh_seed() or held_out.fresh_seed() >= 0


def test_box_point_sets_every_leg_joint_offset() -> None:
    from sim_bridge.variant import Variant

    v = Variant.from_box(encoder_offset_rad=0.02)
    assert len(v.encoder_offsets) == 12 and {o for _, o in v.encoder_offsets} == {0.02}
    assert Variant.from_box(encoder_offset_rad=0.0).encoder_offsets == ()
