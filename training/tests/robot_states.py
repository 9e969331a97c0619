"""Robot states the MDP tests start from (shared by the test modules of this folder)."""

from __future__ import annotations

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
