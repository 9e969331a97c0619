"""Domain randomisation over the robustness box (sim_bridge/box.py): the ranges cover the box,
the draws land where they say, and reemc_walk_v1's configuration draws exactly as before."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from robot_states import standing
from sim_bridge import box

from reemc_train import actuation, mdp
from reemc_train.backend_native import randomize_model
from reemc_train.robot import Robot
from reemc_train.robot_state import robot_consts

BOX = mdp.EnvConfig(
    dr=dataclasses.replace(mdp.BOX_DR, box_full_prob=1.0), cmd_change_s=mdp.BOX_CMD_CHANGE_S
)
INNER = mdp.EnvConfig(dr=mdp.BOX_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S)
V1 = mdp.EnvConfig()


def test_box_dr_covers_every_axis_of_the_box(robot: Robot) -> None:
    dr, a = mdp.BOX_DR, box.AXIS
    assert dr.whole_mass_kg is not None and dr.effort_blend is not None
    for rng_, axis in (
        (dr.whole_mass_kg, "mass_kg"),
        (dr.kp_scale, "kp_scale"),
        (dr.kd_scale, "kd_scale"),
        (dr.friction, "friction"),
        (dr.effort_blend, "effort_blend"),
        (dr.noise_scale, "noise_scale"),
    ):
        assert rng_[0] <= a[axis].lo and rng_[1] >= a[axis].hi, axis
    assert dr.imu_tilt_deg >= a["imu_roll_deg"].hi and dr.imu_tilt_deg >= a["imu_pitch_deg"].hi
    # two control periods of latency, in the MJCF's physics steps
    assert dr.latency_substeps[1] >= a["latency_periods"].hi * robot.control_substeps
    # the box's mass axis is the model's: nominal = the MJCF's whole-robot mass
    assert a["mass_kg"].nominal == pytest.approx(robot.mass, abs=0.01)


def test_whole_robot_mass_spans_the_box(robot: Robot) -> None:
    totals = []
    for i in range(64):
        m = randomize_model(robot, BOX, jax.random.PRNGKey(i))
        totals.append(float(m.body_mass.sum()))
    lo, hi = box.AXIS["mass_kg"].lo, box.AXIS["mass_kg"].hi
    # per-link jitter (+-5 %) around a drawn whole-robot mass: both ends reached, none absurd
    assert min(totals) < lo + 2.0 and max(totals) > hi - 2.0
    assert min(totals) > 0.9 * lo and max(totals) < 1.1 * hi


def test_effort_limits_are_drawn_between_urdf_and_mjcf(robot: Robot) -> None:
    limits = np.stack(
        [
            randomize_model(robot, BOX, jax.random.PRNGKey(i)).actuator_forcerange[:, 1]
            for i in range(32)
        ]
    )
    urdf, mjcf = robot.urdf_effort_limit, robot.effort_limit
    assert np.all(limits <= mjcf + 1e-9)
    # the blend's margin reaches a little below the URDF's: never below 95 % of the way down
    assert np.all(limits >= urdf - 0.05 * (mjcf - urdf) - 1e-9)
    assert np.all(limits.min(axis=0) < urdf + 0.2 * (mjcf - urdf))
    # the knee: the URDF's 140.4 N·m against our 284
    knee = robot.joint_names.index("leg_left_4_joint")
    assert urdf[knee] == pytest.approx(140.4)


def test_v1_configuration_draws_as_before(robot: Robot) -> None:
    """The draws of a v1 configuration are the ones its training saw: the old sample_physics
    (five keys, uniform) rewritten here, and no IMU mount, unit noise, commands every 10 s."""
    key = jax.random.PRNGKey(3)
    ps = mdp.sample_physics(V1, robot.model.nbody, robot.nu, key, model_mass=robot.mass)
    k = jax.random.split(key, 5)
    dr = V1.dr
    u = lambda kk, r, s=(): jax.random.uniform(kk, s, minval=r[0], maxval=r[1])  # noqa: E731
    assert float(ps.friction) == float(u(k[0], dr.friction))
    np.testing.assert_array_equal(
        ps.mass_scale, u(k[1], dr.mass_scale, (robot.model.nbody,)).at[0].set(1.0)
    )
    assert float(ps.base_mass_add) == float(u(k[2], dr.base_mass_add_kg))
    np.testing.assert_array_equal(ps.kp_scale, u(k[3], dr.kp_scale, (robot.nu,)))
    np.testing.assert_array_equal(ps.effort_blend, np.ones(robot.nu))
    rc = robot_consts(robot, V1)
    rs = standing(rc)
    ms = mdp.reset_mdp(V1, rc, rs, jax.random.PRNGKey(0))
    np.testing.assert_array_equal(ms.imu_quat, [1.0, 0.0, 0.0, 0.0])
    assert float(ms.noise_scale) == 1.0
    assert int(ms.next_cmd_tick) == round(V1.cmd_resample_s / rc.dt)


def test_imu_mount_shows_in_projected_gravity_and_yaw_rate(robot: Robot) -> None:
    rc = robot_consts(robot, BOX)
    ms = mdp.reset_mdp(BOX, rc, standing(rc), jax.random.PRNGKey(0))
    roll = np.deg2rad(3.0)
    mount = mdp.quat_from_rpy(jnp.asarray(roll), jnp.zeros(()), jnp.zeros(()))
    ms = ms._replace(imu_quat=mount)
    quiet = dataclasses.replace(BOX, dr=dataclasses.replace(BOX.dr, enabled=False))
    obs = mdp.observation(quiet, rc, standing(rc), ms, None)
    g = np.asarray(obs[mdp.OBS_SLICES["projected_gravity"]])
    # at rest, level base: gravity seen 3 degrees off in the IMU's roll
    assert np.degrees(np.arctan2(g[1], -g[2])) == pytest.approx(-3.0, abs=1e-4)
    # a pure yaw rate of the base shows as cos(3 deg) of it about the IMU's z
    spin = standing(rc)._replace(gyro=jnp.array([0.0, 0.0, 1.0]))
    obs = mdp.observation(quiet, rc, spin, ms, None)
    assert float(obs[0]) == pytest.approx(BOX.yaw_rate_obs_scale * np.cos(roll), rel=1e-5)


def test_box_draws_imu_mounts_and_noise_within_their_ranges(robot: Robot) -> None:
    rc = robot_consts(robot, BOX)
    tilts, noise = [], []
    for i in range(200):
        ms = mdp.reset_mdp(BOX, rc, standing(rc), jax.random.PRNGKey(i))
        g = np.asarray(mdp.quat_rotate_inverse(ms.imu_quat, jnp.array([0.0, 0.0, -1.0])))
        tilts.append(np.degrees(np.arccos(-g[2])))
        noise.append(float(ms.noise_scale))
    lim = BOX.dr.imu_tilt_deg
    assert max(tilts) <= np.hypot(lim, lim) + 1e-3 and max(tilts) > 0.7 * lim
    assert min(noise) >= BOX.dr.noise_scale[0] and max(noise) <= BOX.dr.noise_scale[1]
    assert max(noise) > 2.0


def test_commands_change_every_one_to_three_seconds(robot: Robot) -> None:
    rc = robot_consts(robot, BOX)
    rs = standing(rc)
    ms = mdp.reset_mdp(BOX, rc, rs, jax.random.PRNGKey(1))
    step = jax.jit(lambda m: mdp.step_mdp(BOX, rc, rs, m, jnp.zeros(12)).ms)
    changes, last = [], ms.command
    for k in range(1, 1500):  # 30 s
        ms = step(ms)
        if not np.array_equal(ms.command, last):
            changes.append(k)
        last = ms.command
    gaps = np.diff([0, *changes]) * rc.dt
    # a redraw can repeat the command (zeros): changes are at least 1 s apart, and come often
    assert len(changes) >= 30 / 3.0 - 2 and np.all(gaps >= BOX.cmd_change_s[0] - 1e-9)


def test_latency_queue_delays_a_target_by_exactly_its_substeps() -> None:
    sub, nu = 4, 2
    for lat in range(0, 9):
        depth = actuation.history_depth(lat, sub)
        hist = np.zeros((depth, nu))
        acting = []
        for k in range(5):  # target k is k+1 everywhere
            hist = actuation.push_target(hist, np.full(nu, k + 1.0), np)
            acting += list(actuation.substep_targets(hist, lat, sub, np)[:, 0])
        # target k acts from substep k*sub + lat on
        expect = [max((t - lat) // sub + 1, 0) for t in range(5 * sub)]
        assert acting == expect, lat


def test_inner_box_draws_keep_most_axes_near_nominal(robot: Robot) -> None:
    """With box_full_prob p each axis is drawn whole with probability p, else from its inner
    half: extremes still come, but rarely all at once."""
    p = INNER.dr.box_full_prob
    assert 0.0 < p < 1.0
    kp = np.stack([np.asarray(_draw(INNER, robot, i).kp_scale) for i in range(400)])
    lo, hi = INNER.dr.kp_scale
    inner = (1.0 + INNER.dr.box_inner * (lo - 1.0), 1.0 + INNER.dr.box_inner * (hi - 1.0))
    outside = ((kp < inner[0]) | (kp > inner[1])).any(axis=1)  # a draw used the whole range
    assert kp.min() >= lo and kp.max() <= hi
    # a whole-range draw lands outside the inner half about half the time: ~p / 2 of draws
    assert 0.5 * p / 2 < outside.mean() < 2.0 * p
    lat = [int(mdp.latency_draw(INNER.dr, jax.random.PRNGKey(i))) for i in range(400)]
    assert min(lat) == 0 and max(lat) == INNER.dr.latency_substeps[1]
    assert np.mean(np.asarray(lat) <= 4) > 0.7  # mostly within the inner half (one period)


def _draw(cfg: mdp.EnvConfig, robot: Robot, i: int) -> mdp.PhysicsSample:
    return mdp.sample_physics(
        cfg, robot.model.nbody, robot.nu, jax.random.PRNGKey(i), model_mass=robot.mass
    )
