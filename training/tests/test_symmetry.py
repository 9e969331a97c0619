"""The left-right mirror derived from the MJCF, checked against the physics, and the mirror loss."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from robot_states import mstate

from reemc_train import mdp, privileged, symmetry
from reemc_train.config import PPOConfig
from reemc_train.mdp_types import OBS_SIZE, OBS_SLICES
from reemc_train.networks import make_networks
from reemc_train.robot import Robot
from reemc_train.robot_state import STATE_SPEC, StateLayout, robot_consts, robot_state_from_arrays

CFG = mdp.EnvConfig(dr=mdp.DomainRandomization(enabled=False))


@pytest.fixture(scope="module")
def mirror(robot: Robot) -> symmetry.Mirror:
    return symmetry.Mirror.of(robot)


def test_joints_pair_by_side_and_yaw_and_roll_change_sign(
    robot: Robot, mirror: symmetry.Mirror
) -> None:
    names = robot.joint_names
    for i, n in enumerate(names):
        partner = names[mirror.action.index[i]]
        assert partner == n.replace("left", "@").replace("right", "left").replace("@", "right")
        # REEM-C's legs: 1 hip yaw, 2 hip roll, 3 hip pitch, 4 knee, 5 ankle pitch, 6 ankle roll
        k = int(n.split("_")[2])
        assert mirror.action.sign[i] == (-1.0 if k in (1, 2, 6) else 1.0), n


def test_mirrors_are_their_own_inverse(mirror: symmetry.Mirror) -> None:
    x = np.random.default_rng(0).normal(size=(5, OBS_SIZE))
    np.testing.assert_array_equal(mirror.obs(mirror.obs(x)), x)
    a = np.random.default_rng(1).normal(size=12)
    np.testing.assert_array_equal(mirror.action(mirror.action(a)), a)
    m = mirror.obs.matrix()
    np.testing.assert_array_equal(m @ m, np.eye(OBS_SIZE))
    np.testing.assert_allclose(m @ x[0], mirror.obs(x[0]))


def test_an_asymmetric_model_is_refused(robot: Robot) -> None:
    bent = robot.default_q.copy()
    bent[robot.joint_names.index("leg_left_2_joint")] = 0.1
    with pytest.raises(symmetry.MirrorError, match="stand pose"):
        symmetry.joint_mirror(dataclasses.replace(robot, default_q=bent))
    lower = robot.lower.copy()
    lower[0] -= 0.1
    with pytest.raises(symmetry.MirrorError, match="lower limits"):
        symmetry.joint_mirror(dataclasses.replace(robot, lower=lower))


def _reflect_state(robot: Robot, qpos: np.ndarray, qvel: np.ndarray, mirror: symmetry.Mirror):
    """The robot's state reflected in the world's x-z plane."""
    qp, qv = qpos.copy(), qvel.copy()
    qp[1] = -qpos[1]
    w, x, y, z = qpos[3:7]
    qp[3:7] = (w, -x, y, -z)  # the rotation conjugated by the reflection
    qv[0:3] = symmetry.POLAR * qvel[0:3]  # linear velocity (world)
    qv[3:6] = symmetry.PSEUDO * qvel[3:6]  # angular velocity (body)
    qp[robot.qpos_adr] = mirror.action(qpos[robot.qpos_adr])
    qv[robot.qvel_adr] = mirror.action(qvel[robot.qvel_adr])
    return qp, qv


def test_the_observation_of_a_mirrored_state_is_the_mirrored_observation(
    robot: Robot, mirror: symmetry.Mirror
) -> None:
    """The whole chain the policy sees (MuJoCo state, sensors, the MDP's observation and clock)
    for a random state and its reflection: the mirror derived from names and axes is the one the
    physics makes."""
    m = robot.model
    lay, rc = StateLayout(robot), robot_consts(robot, CFG)
    rng = np.random.default_rng(3)
    half_cycle = int(round(CFG.clock.cycle_s / 2 / rc.dt))

    def obs(qpos, qvel, cmd, tick, last_action):
        d = mujoco.MjData(m)
        d.qpos[:], d.qvel[:] = qpos, qvel
        mujoco.mj_forward(m, d)
        state = np.zeros(lay.nstate)
        mujoco.mj_getState(m, d, state, STATE_SPEC)
        rs = robot_state_from_arrays(lay, jnp.asarray(state), jnp.asarray(d.sensordata))
        ms = mstate(rc, cmd, tick, last_action=jnp.asarray(last_action, jnp.float32))
        return np.asarray(mdp.observation(CFG, rc, rs, ms, None))

    for _ in range(5):
        qpos = robot.init_qpos.copy()
        qpos[0:3] += rng.normal(scale=0.1, size=3)
        q = rng.normal(size=4)
        qpos[3:7] = q / np.linalg.norm(q) * np.sign(q[0])
        qpos[robot.qpos_adr] = rng.uniform(robot.lower, robot.upper)
        qvel = rng.normal(size=m.nv)
        cmd = rng.uniform(CFG.cmd_lower, CFG.cmd_upper)
        last = rng.uniform(-1, 1, 12)
        tick = int(rng.integers(0, 200))
        o = obs(qpos, qvel, cmd, tick, last)
        qp, qv = _reflect_state(robot, qpos, qvel, mirror)
        cmd_m = cmd * np.array([1.0, -1.0, -1.0])
        om = obs(qp, qv, cmd_m, tick + half_cycle, mirror.action(last))
        np.testing.assert_allclose(om, mirror.obs(o), atol=2e-5)
        # the clock's mirror really is half a cycle, and the rest is not trivially equal
        assert not np.allclose(om[OBS_SLICES["clock"]], o[OBS_SLICES["clock"]])


def _linear_policy(w: jax.Array):
    def apply(normalizer, params, obs):
        return obs @ params.T

    return apply, w


def test_the_loss_is_zero_for_a_symmetric_policy_and_descends_towards_one(
    mirror: symmetry.Mirror,
) -> None:
    key = jax.random.PRNGKey(0)
    w = jax.random.normal(key, (24, OBS_SIZE))  # loc (12) and scale (12), as Brax's head
    ma, mo = jnp.asarray(mirror.action.matrix()), jnp.asarray(mirror.obs.matrix())
    w_sym = w.at[:12].set((w[:12] + ma @ w[:12] @ mo) / 2)
    obs = jax.random.normal(jax.random.PRNGKey(1), (64, OBS_SIZE))
    apply, _ = _linear_policy(w)
    assert float(symmetry.symmetry_loss(apply, None, w_sym, obs, mirror)) < 1e-10
    loss = lambda p: symmetry.symmetry_loss(apply, None, p, obs, mirror)  # noqa: E731
    before = float(loss(w))
    assert before > 0.1
    p = w
    for _ in range(50):
        p = p - 0.05 * jax.grad(loss)(p)
    assert float(loss(p)) < 0.2 * before


def test_the_loss_reads_only_the_actor_s_key_of_brax_s_networks(mirror: symmetry.Mirror) -> None:
    from brax.training.acme import running_statistics, specs

    cfg = PPOConfig(policy_hidden=(16,), value_hidden=(16,), critic="privileged")
    sizes = {privileged.ACTOR_KEY: (OBS_SIZE,), privileged.CRITIC_KEY: (privileged.CRITIC_SIZE,)}
    net = make_networks(cfg, sizes, 12)
    params = net.policy_network.init(jax.random.PRNGKey(0))
    spec = {k: specs.Array(v, jnp.float32) for k, v in sizes.items()}
    norm = running_statistics.init_state(spec)
    k1, k2 = jax.random.split(jax.random.PRNGKey(2))
    obs = {
        privileged.ACTOR_KEY: jax.random.normal(k1, (8, 3, OBS_SIZE)),
        privileged.CRITIC_KEY: jax.random.normal(k2, (8, 3, privileged.CRITIC_SIZE)),
    }
    apply = net.policy_network.apply
    loss = symmetry.symmetry_loss(apply, norm, params, obs, mirror, privileged.ACTOR_KEY)
    assert np.isfinite(float(loss)) and float(loss) > 0.0
    # the critic's numbers do not enter
    other = {**obs, privileged.CRITIC_KEY: jnp.zeros_like(obs[privileged.CRITIC_KEY])}
    again = symmetry.symmetry_loss(apply, norm, params, other, mirror, privileged.ACTOR_KEY)
    assert float(again) == pytest.approx(float(loss))
