"""Robot states the MDP tests start from (shared by the test modules of this folder)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reemc_train import mdp


def standing(rc: mdp.RobotConsts, **kw: object) -> mdp.RobotState:
    """At rest in the default pose, 0.8 m up, level, each foot carrying half the weight."""
    w = rc.mass * 9.81
    rs = mdp.RobotState(
        base_pos=jnp.array([0.0, 0.0, 0.8]),
        base_quat=jnp.array([1.0, 0.0, 0.0, 0.0]),
        base_linvel=jnp.zeros(3),
        gyro=jnp.zeros(3),
        q=rc.default_q,
        qd=jnp.zeros(12),
        tau=jnp.zeros(12),
        foot_force=jnp.array([w / 2, w / 2]),
        foot_linvel=jnp.zeros((2, 3)),
        foot_pos=jnp.array([[0.0, 0.075, 0.0], [0.0, -0.075, 0.0]]),
        head_pos=jnp.array([0.0, 0.0, 1.48]),
    )
    return rs._replace(**kw)  # type: ignore[arg-type]


def mstate(rc: mdp.RobotConsts, cmd=(0.0, 0.0, 0.0), tick: int = 0, **kw: object) -> mdp.MdpState:
    """The MDP's memory mid-episode: no push or command change due, the IMU on the base."""
    ms = mdp.MdpState(
        command=jnp.asarray(cmd, jnp.float32),
        tick=jnp.asarray(tick, jnp.int32),
        last_action=jnp.zeros(12),
        last_qd=jnp.zeros(12),
        last_last_qd=jnp.zeros(12),
        last_contact=jnp.array([True, True]),
        segment=jnp.asarray(0, jnp.int32),
        segment_rewarded=jnp.asarray(True),
        next_push_tick=jnp.asarray(10**6, jnp.int32),
        rng=jax.random.PRNGKey(0),
        imu_quat=jnp.array([1.0, 0.0, 0.0, 0.0]),
        noise_scale=jnp.asarray(1.0),
        next_cmd_tick=jnp.asarray(10**6, jnp.int32),
    )
    return ms._replace(**kw)  # type: ignore[arg-type]
