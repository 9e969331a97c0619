"""The asymmetric actor-critic (issue 22): the critic's privileged observation, the box drawn as
it is asked, and the actor kept exactly as the contract knows it."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from robot_states import standing

from reemc_train import box_draw, mdp, privileged
from reemc_train.backend_native import NativeEnv, draw_variant, randomize_model
from reemc_train.config import PPOConfig
from reemc_train.export import actor_params, tensors
from reemc_train.networks import critic_stats, make_networks
from reemc_train.ppo_native import (
    CriticStats,
    initial_state,
    make_optimizer,
    obs_shapes,
    to_asymmetric,
    train,
)
from reemc_train.robot import Robot
from reemc_train.robot_state import robot_consts
from reemc_train.run_folder import brax_params

BOX = mdp.EnvConfig(dr=mdp.BOX_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S)
MIX = mdp.EnvConfig(dr=mdp.BOX_MIXTURE_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S)


def _features(robot: Robot, m) -> privileged.PhysicsFeatures:
    nominal = privileged.model_fields(robot.model)
    return privileged.physics_features(nominal, privileged.model_fields(m), robot.qvel_adr, np)


def test_the_nominal_model_reads_as_nominal(robot: Robot) -> None:
    f = _features(robot, robot.model)
    for name in ("kp_scale", "kd_scale", "effort_scale", "damping_scale", "armature_scale"):
        np.testing.assert_allclose(getattr(f, name), 1.0, err_msg=name)
    assert float(f.mass_scale) == pytest.approx(1.0)
    assert float(f.friction) == pytest.approx(robot.model.pair_friction[0, 0])
    np.testing.assert_allclose(f.frictionloss, 0.0)


def test_the_critic_sees_the_draw_the_physics_runs(robot: Robot) -> None:
    """The features are read back from the randomised model: they are what a sample drew."""
    key = jax.random.PRNGKey(5)
    ps = mdp.sample_physics(MIX, robot.model.nbody, robot.nu, key, model_mass=robot.mass)
    m = randomize_model(robot, MIX, key)
    f = _features(robot, m)
    np.testing.assert_allclose(f.kp_scale, ps.kp_scale, rtol=1e-5)
    np.testing.assert_allclose(f.kd_scale, ps.kd_scale, rtol=1e-5)
    np.testing.assert_allclose(f.damping_scale, ps.damping_scale, rtol=1e-5)
    np.testing.assert_allclose(f.armature_scale, ps.armature_scale, rtol=1e-5)
    np.testing.assert_allclose(f.frictionloss, ps.frictionloss, rtol=1e-5)
    assert float(f.friction) == pytest.approx(float(ps.friction), rel=1e-5)
    total = robot.mass * float(np.mean(ps.mass_scale[1:])) + float(ps.base_mass_add)
    assert float(f.mass_scale) * robot.mass == pytest.approx(total, rel=0.06)
    # and the drive draws land in their ranges, while a box (v2) configuration keeps the MJCF's
    dr = MIX.dr
    assert dr.joint_damping_scale and dr.armature_scale and dr.frictionloss_nm
    assert np.all((ps.damping_scale >= dr.joint_damping_scale[0]) & (ps.damping_scale <= 2.0))
    assert np.all((ps.frictionloss >= 0.0) & (ps.frictionloss <= dr.frictionloss_nm[1]))
    m2 = randomize_model(robot, BOX, key)
    np.testing.assert_array_equal(m2.dof_damping, robot.model.dof_damping)
    np.testing.assert_array_equal(m2.dof_armature, robot.model.dof_armature)
    np.testing.assert_array_equal(m2.dof_frictionloss, robot.model.dof_frictionloss)


def test_critic_observation_layout(robot: Robot) -> None:
    rc = robot_consts(robot, BOX)
    rs = standing(rc, base_linvel=jnp.array([0.3, 0.0, 0.0]))
    ms = mdp.reset_mdp(BOX, rc, rs, jax.random.PRNGKey(0))
    obs = mdp.observation(BOX, rc, rs, ms, jax.random.PRNGKey(1))
    f = _features(robot, robot.model)
    priv = privileged.critic_observation(
        rc, rs, ms, obs, f, jnp.asarray(0.02), jnp.array([0.5, 0.0])
    )
    assert priv.shape == (privileged.CRITIC_SIZE,)
    sl, o = {}, 0
    for name, n in privileged.CRITIC_SEGMENTS:
        sl[name] = slice(o, o + n)
        o += n
    np.testing.assert_array_equal(priv[sl["actor"]], obs)
    np.testing.assert_allclose(priv[sl["base_linvel"]], [0.3, 0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(priv[sl["gravity"]], [0.0, 0.0, -1.0], atol=1e-6)
    np.testing.assert_allclose(priv[sl["foot_force"]], [0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(priv[sl["push"]], [0.5, 0.0])
    assert float(priv[sl["latency_s"]][0]) == pytest.approx(0.02)
    roll, pitch = mdp.roll_pitch(ms.imu_quat)
    np.testing.assert_allclose(priv[sl["imu_roll_pitch"]], [roll, pitch], atol=1e-6)
    assert float(priv[sl["noise_scale"]][0]) == pytest.approx(float(ms.noise_scale))


def test_scenarios_are_shaped_like_the_box(robot: Robot) -> None:
    dr = MIX.dr
    rg = box_draw.training_ranges(dr, robot.mass)
    draws = np.asarray(
        jax.vmap(lambda k: box_draw.scenario(dr, rg, k))(
            jax.random.split(jax.random.PRNGKey(0), 4000)
        )
    )
    a = np.abs(draws)
    nominal = np.all(a <= box_draw.NOMINAL_REACH, axis=1)
    one_axis = (np.sum(a >= box_draw.FAR_REACH[0], axis=1) == 1) & (
        np.sum(a > box_draw.NOMINAL_REACH, axis=1) == 1
    )
    corner = np.all((a >= box_draw.HALF_REACH[0]) & (a <= box_draw.HALF_REACH[1]), axis=1)
    w = np.asarray(dr.box_mixture) / np.sum(dr.box_mixture)
    for share, want in ((nominal.mean(), w[0]), (one_axis.mean(), w[1]), (corner.mean(), w[2])):
        assert share == pytest.approx(want, abs=0.03)
    # every axis is the far one about equally often, and an axis whose nominal is at an end
    # (latency 0, the MJCF's effort limits) always goes the other way
    far = np.argmax(a[one_axis], axis=1)
    counts = np.bincount(far, minlength=len(box_draw.AXES))
    assert counts.min() > 0.6 * counts.mean()
    lat, eff = box_draw.IDX["latency_periods"], box_draw.IDX["effort_blend"]
    for k, sign in ((lat, 1.0), (eff, -1.0)):
        far_here = np.zeros(len(draws), bool)
        far_here[np.flatnonzero(one_axis)[far == k]] = True
        assert far_here.sum() > 50
        assert np.all(np.sign(draws[corner | far_here, k]) == sign)
    # positions map onto the training ranges' ends and nominal
    for name in box_draw.AXES:
        lo, hi, nom = np.asarray(rg[box_draw.IDX[name]])
        if hi - nom > 0:
            assert float(box_draw.value(rg, jnp.asarray(1.0), name)) == pytest.approx(hi)
        if nom - lo > 0:
            assert float(box_draw.value(rg, jnp.asarray(-1.0), name)) == pytest.approx(lo)
        assert float(box_draw.value(rg, jnp.asarray(0.0), name)) == pytest.approx(nom)


@pytest.mark.parametrize("draw", ["mixture", "adr"])
def test_episodes_follow_their_variants_scenario(robot: Robot, draw: str) -> None:
    """One axis far means one: latency, IMU mount and noise of each env's episode sit at its
    physics variant's positions (within the per-episode jitter), for the mixture's scenarios and
    the curriculum's alike."""
    cfg = MIX if draw == "mixture" else dataclasses.replace(MIX, dr=mdp.BOX_ADR_DR)
    env = NativeEnv(robot, cfg, 96, seed=3, n_variants=32)
    env.reset()
    rg = box_draw.training_ranges(MIX.dr, robot.mass)
    scen = np.asarray(env.scenario)
    j = box_draw.JOINT_JITTER
    for i in range(env.n):
        p = scen[i]
        for axis, got in (
            ("latency_periods", float(env.latency[i])),
            ("noise_scale", float(env.ms.noise_scale[i])),
            ("imu_roll_deg", float(np.rad2deg(mdp.roll_pitch(env.ms.imu_quat[i])[0]))),
        ):
            k = box_draw.IDX[axis]
            lo_p, hi_p = np.clip(p[k] - j, -1, 1), np.clip(p[k] + j, -1, 1)
            ends = sorted(float(box_draw.value(rg, jnp.asarray(x), axis)) for x in (lo_p, hi_p))
            slack = 1.0 if axis == "latency_periods" else 1e-4  # latency is floored
            assert ends[0] - slack <= got <= ends[1] + 1e-4, (i, axis, p[k], got, ends)
    # the scenario is the one the variant's physics followed, drawn once: the same physics
    # come of that scenario given explicitly (the curriculum's way); a v1-style draw has none
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    model, p = draw_variant(robot, MIX, keys[0])
    assert np.any(p != 0.0)
    np.testing.assert_array_equal(p, np.asarray(mdp.physics_scenario(MIX, keys[0], robot.mass)))
    again = randomize_model(robot, MIX, keys[0], p)
    for field in ("actuator_gainprm", "body_mass", "pair_friction", "actuator_forcerange"):
        np.testing.assert_array_equal(getattr(again, field), getattr(model, field))
    np.testing.assert_array_equal(
        draw_variant(robot, BOX, keys[0]).scenario, np.zeros(len(box_draw.AXES))
    )


def test_the_actor_survives_the_new_critic_exactly(robot: Robot) -> None:
    """Starting the privileged critic keeps the actor and its normaliser bit for bit: the
    exported tensors (the contract's) are the same before and after."""
    sym = PPOConfig()
    asym = dataclasses.replace(sym, critic="privileged")
    net_s = make_networks(sym, obs_shapes(sym), robot.nu)
    ts = initial_state(net_s, make_optimizer(sym), obs_shapes(sym), seed=0)
    rng = np.random.default_rng(0)
    n = ts.normalizer
    ts = ts._replace(
        normalizer=n.replace(
            mean=jnp.asarray(rng.normal(size=mdp.OBS_SIZE), jnp.float32),
            std=jnp.asarray(rng.uniform(0.5, 2, mdp.OBS_SIZE), jnp.float32),
        )
    )
    net_a = make_networks(asym, obs_shapes(asym), robot.nu)
    ts2 = to_asymmetric(ts, net_a, make_optimizer(asym))
    stats = CriticStats()
    batch = jnp.asarray(rng.normal(2.0, 3.0, (64, 5, privileged.CRITIC_SIZE)), jnp.float32)
    mean, var = stats.add(batch[:32])
    mean, var = stats.add(batch[32:])
    ts2 = ts2._replace(normalizer=critic_stats(ts2.normalizer, mean, var))
    flat = np.asarray(batch).reshape(-1, privileged.CRITIC_SIZE)
    np.testing.assert_allclose(mean, flat.mean(axis=0), rtol=1e-4)
    np.testing.assert_allclose(
        ts2.normalizer.std[privileged.CRITIC_KEY], flat.std(axis=0), rtol=1e-4
    )
    a, b = (
        tensors(actor_params(brax_params(ts)), robot.nu),
        tensors(actor_params(brax_params(ts2)), robot.nu),
    )
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the value network is the new one, on the privileged input
    kernel = ts2.params.value["params"]["hidden_0"]["kernel"]
    assert kernel.shape[0] == privileged.CRITIC_SIZE


def test_a_frozen_actor_stays_while_the_critic_learns(robot: Robot, tmp_path: Path) -> None:
    """Two iterations of the native trainer with the actor frozen: the policy's parameters are
    unchanged, the value network's moved, and the metrics say it was frozen."""
    cfg = PPOConfig(num_envs=32, unroll_length=8, num_minibatches=2, num_updates_per_batch=1)
    cfg = dataclasses.replace(cfg, critic="privileged", policy_frozen_until=10**9)
    env = NativeEnv(robot, BOX, cfg.num_envs, seed=0, nthread=1, critic_obs=True)
    sym = dataclasses.replace(cfg, critic="actor")
    ts0 = initial_state(
        make_networks(sym, obs_shapes(sym), robot.nu), make_optimizer(sym), obs_shapes(sym), 0
    )
    rows: list[dict[str, float]] = []
    ts = train(env, cfg, 2 * 32 * 8, resume=ts0, on_iteration=lambda _t, m: rows.append(m))
    same = jax.tree.map(
        lambda x, y: bool(np.array_equal(x, y)), ts0.params.policy, ts.params.policy
    )
    assert all(jax.tree.leaves(same))
    v = ts.params.value["params"]["hidden_0"]["kernel"]
    assert v.shape[0] == privileged.CRITIC_SIZE
    assert [r["policy_frozen"] for r in rows] == [1.0, 1.0]
    assert isinstance(ts.normalizer.mean, dict)
    assert float(jnp.max(ts.normalizer.std[privileged.CRITIC_KEY])) > 0.01


def test_the_curriculum_widens_where_the_policy_holds_and_narrows_where_it_falls(
    robot: Robot, tmp_path: Path
) -> None:
    from reemc_train.curriculum import AdrSettings, Curriculum

    rg = np.asarray(box_draw.training_ranges(mdp.BOX_ADR_DR, robot.mass))
    c = Curriculum(AdrSettings(trials=10))
    rng = np.random.default_rng(0)
    scen, probe = c.draw(400, rng, rg)
    a = np.abs(scen)
    # every axis inside its reach; probes sit exactly on their boundary; a side of zero length
    # (latency below 0, effort limits above the MJCF's) is never drawn nor probed
    assert np.all(a <= 0.5 + 1e-6)
    lat, eff = box_draw.IDX["latency_periods"], box_draw.IDX["effort_blend"]
    assert np.all(scen[:, lat] >= 0) and np.all(scen[:, eff] <= 0)
    assert not np.any(np.isin(probe, [lat * 2 + 0, eff * 2 + 1]))
    for i in np.flatnonzero(probe >= 0):
        axis, side = divmod(int(probe[i]), 2)
        assert scen[i, axis] == pytest.approx(0.5 if side else -0.5)
    assert 0.35 < np.mean(probe >= 0) < 0.65
    kp_hi, kp_lo = box_draw.IDX["kp_scale"] * 2 + 1, box_draw.IDX["kp_scale"] * 2
    c.record(
        np.array([kp_hi] * 10 + [kp_lo] * 10 + [-1] * 5),
        np.array([False] * 10 + [True] * 10 + [True] * 5),
    )
    moved = c.update()
    assert c.reach[box_draw.IDX["kp_scale"], 1] == pytest.approx(0.6)
    assert c.reach[box_draw.IDX["kp_scale"], 0] == pytest.approx(0.4)
    assert len(moved) == 2 and c.tried.sum() == 0
    # saved and resumed as it stood
    c.save(tmp_path / "adr.json")
    c2 = Curriculum.load(tmp_path / "adr.json")
    np.testing.assert_array_equal(c2.reach, c.reach)
    assert c2.moves == 2


def test_native_env_records_the_curriculum_s_episodes(robot: Robot) -> None:
    cfg = mdp.EnvConfig(dr=mdp.BOX_ADR_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S)
    env = NativeEnv(robot, cfg, 32, seed=1, nthread=1, n_variants=8)
    assert env.adr is not None
    env.reset()
    # a variant's envs follow its scenario (the curriculum's draw), as with the mixture
    np.testing.assert_array_equal(np.asarray(env.scenario[0]), np.asarray(env.scenario[8]))
    for _ in range(30):  # zero actions: some fall; the probed ones are counted
        env.step(jnp.zeros((32, robot.nu)))
    fell_probed = env.adr.tried.sum()
    env.redraw_variants()  # survivors of < 5 s are not counted; the epoch moves on
    assert env.adr.tried.sum() == fell_probed and env.epoch == 2
    # outside its curriculum (the evaluator's DR-on draws) an adr configuration draws as the
    # mixture
    key = jax.random.PRNGKey(0)
    a = mdp.sample_physics(cfg, robot.model.nbody, robot.nu, key, robot.mass)
    b = mdp.sample_physics(MIX, robot.model.nbody, robot.nu, key, robot.mass)
    np.testing.assert_array_equal(a.kp_scale, b.kp_scale)
