"""The critic's observation in the asymmetric actor-critic: what the actor cannot see.

With 0-45 ms of latency, kp/kd x0.55-1.6, a 3.5 deg IMU mount and a noise factor drawn per
episode and invisible to the actor, a critic that sees only the actor's 45 numbers cannot predict
returns, and the advantage it hands PPO is mostly noise. MuJoCo Playground's G1/T1 joystick
tasks and holosoma train the value function on privileged state; so does this one. The actor and
the policy contract are untouched: only the value network reads this vector, in training.

Everything here is derived from what the backends already hold: the physics state
(`RobotState`), the MDP memory (the IMU mount, the noise factor), the model a variant runs
(`physics_features` reads the scales back out of the randomised model's own arrays, so the critic
sees exactly what the physics uses) and the latency queue. Pure JAX over one environment.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from reemc_train.geometry import projected_gravity, quat_rotate_inverse, roll_pitch
from reemc_train.mdp_types import OBS_SIZE, MdpState, RobotConsts, RobotState

# Brax's PPO networks take the actor's and the critic's inputs from one observation dict
ACTOR_KEY = "state"
CRITIC_KEY = "privileged_state"


class PhysicsFeatures(NamedTuple):
    """One model variant's draws, as the critic sees them (nominal 1 for every scale)."""

    kp_scale: Any  # (nu,)
    kd_scale: Any  # (nu,)
    effort_scale: Any  # (nu,) effort limit / the MJCF's
    friction: Any  # () floor-foot sliding friction of the first contact pair
    mass_scale: Any  # () whole-robot mass / the MJCF's
    damping_scale: Any  # (nu,) joint damping / the MJCF's (1 where the MJCF has none)
    armature_scale: Any  # (nu,)
    frictionloss: Any  # (nu,) N m (the MJCF has none: a scale of 0 would stay 0)


CRITIC_SEGMENTS: tuple[tuple[str, int], ...] = (
    ("actor", OBS_SIZE),  # the actor's observation as it saw it (noise and mount included)
    ("base_linvel", 3),  # base frame, noise-free
    ("gyro", 3),  # base frame, noise-free (not the IMU's frame)
    ("gravity", 3),  # base frame, true
    ("joint_pos", 12),  # q - default, noise-free
    ("joint_vel", 12),
    ("base_height", 1),
    ("foot_force", 2),  # / (m g)
    ("foot_height", 2),
    ("push", 2),  # the base kick applied after this period (m/s), 0 when none
    ("kp_scale", 12),
    ("kd_scale", 12),
    ("effort_scale", 12),
    ("friction", 1),
    ("mass_scale", 1),
    ("damping_scale", 12),
    ("armature_scale", 12),
    ("frictionloss", 12),
    ("latency_s", 1),
    ("imu_roll_pitch", 2),  # rad
    ("noise_scale", 1),
)
CRITIC_SIZE = sum(n for _, n in CRITIC_SEGMENTS)


def _ratio(x: Any, nominal: Any, xp: Any) -> Any:
    """x / nominal, 1 where the nominal is 0 (a property the MJCF does not give that joint)."""
    safe = xp.where(nominal == 0, 1.0, nominal)
    return xp.where(nominal == 0, 1.0, x / safe)


def physics_features(
    nominal: dict[str, Any], variant: dict[str, Any], dof_adr: Any, xp: Any
) -> PhysicsFeatures:
    """The draws of a variant, read from its model arrays against the nominal model's.

    `nominal` / `variant` map MjModel field names (actuator_gainprm, actuator_biasprm,
    actuator_forcerange, pair_friction, body_mass, dof_damping, dof_armature, dof_frictionloss)
    to arrays; `dof_adr` picks the actuated joints' dofs. `xp` is numpy or jax.numpy (the native
    backend computes this once per variant, MJX inside its step on the traced model)."""
    n, v = nominal, variant
    return PhysicsFeatures(
        kp_scale=_ratio(v["actuator_gainprm"][:, 0], n["actuator_gainprm"][:, 0], xp),
        kd_scale=_ratio(v["actuator_biasprm"][:, 2], n["actuator_biasprm"][:, 2], xp),
        effort_scale=_ratio(v["actuator_forcerange"][:, 1], n["actuator_forcerange"][:, 1], xp),
        friction=v["pair_friction"][0, 0],
        mass_scale=xp.sum(v["body_mass"]) / xp.sum(n["body_mass"]),
        damping_scale=_ratio(v["dof_damping"][dof_adr], n["dof_damping"][dof_adr], xp),
        armature_scale=_ratio(v["dof_armature"][dof_adr], n["dof_armature"][dof_adr], xp),
        frictionloss=v["dof_frictionloss"][dof_adr],
    )


PHYSICS_FIELDS = (
    "actuator_gainprm",
    "actuator_biasprm",
    "actuator_forcerange",
    "pair_friction",
    "body_mass",
    "dof_damping",
    "dof_armature",
    "dof_frictionloss",
)


def model_fields(model: Any) -> dict[str, Any]:
    """The fields `physics_features` reads, from an MjModel or an mjx.Model."""
    return {k: getattr(model, k) for k in PHYSICS_FIELDS}


def critic_observation(
    rc: RobotConsts,
    rs: RobotState,
    ms: MdpState,
    actor_obs: jax.Array,
    phys: PhysicsFeatures,
    latency_s: jax.Array,
    push: jax.Array,
) -> jax.Array:
    """The value network's input, in `CRITIC_SEGMENTS` order."""
    roll, pitch = roll_pitch(ms.imu_quat)
    weight = rc.mass * 9.81
    f = jnp.float32
    parts = [
        actor_obs,
        quat_rotate_inverse(rs.base_quat, rs.base_linvel),
        rs.gyro,
        projected_gravity(rs.base_quat),
        rs.q - rc.default_q,
        rs.qd,
        rs.base_pos[2:3],
        rs.foot_force / weight,
        rs.foot_pos[:, 2],
        push,
        phys.kp_scale,
        phys.kd_scale,
        phys.effort_scale,
        jnp.reshape(phys.friction, (1,)),
        jnp.reshape(phys.mass_scale, (1,)),
        phys.damping_scale,
        phys.armature_scale,
        phys.frictionloss,
        jnp.reshape(latency_s, (1,)),
        jnp.stack([roll, pitch]),
        jnp.reshape(ms.noise_scale, (1,)),
    ]
    return jnp.concatenate([jnp.asarray(p, f).reshape(-1) for p in parts])
