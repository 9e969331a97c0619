"""The reward: the paper's 17 terms and our four, as unweighted functions of one transition, with
the weights of `RewardWeights` applied once (`reward_terms`)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from reemc_train.env_config import EnvConfig, RewardWeights
from reemc_train.gait_clock import (
    clock_gated,
    clock_phase,
    clock_segment,
    standing_command,
    target_stance,
)
from reemc_train.geometry import heading_frame, quat_rotate, roll_pitch
from reemc_train.mdp_types import MdpState, RobotConsts, RobotState

REWARD_NAMES = tuple(f.name for f in dataclasses.fields(RewardWeights))


def feet_offset(rs: RobotState) -> jax.Array:
    """Left foot minus right foot in the heading frame: fore-aft, sideways, up."""
    return heading_frame(rs.base_quat, rs.foot_pos[0] - rs.foot_pos[1])


def feet_lateral_distance(rs: RobotState) -> jax.Array:
    """Left foot minus right foot, sideways in the heading frame (positive: not crossed)."""
    return feet_offset(rs)[1]


def feet_could_cross(cfg: EnvConfig, rc: RobotConsts, rs: RobotState) -> jax.Array:
    """Whether the feet's sideways distance can make them collide: always, or (with
    `feet_cross_needs_overlap`) only while the soles overlap fore-aft in the heading frame."""
    if not cfg.feet_cross_needs_overlap:
        return jnp.array(True)
    return jnp.abs(feet_offset(rs)[0]) < rc.sole_length


def contact(rs: RobotState, rc: RobotConsts) -> jax.Array:
    """Measured foot contact: more than 5 % of body weight on the sole."""
    return rs.foot_force > 0.05 * rc.mass * 9.81


def raw_terms(
    cfg: EnvConfig,
    rc: RobotConsts,
    rs: RobotState,
    ms: MdpState,
    action: jax.Array,
    done: jax.Array,
) -> dict[str, jax.Array]:
    """Each reward term (`RewardWeights`' names) before its weight: what a term measures, to log
    and test. `ms` is the state the action was chosen in (its command, clock tick and previous
    action)."""
    cmd = ms.command
    v_xy = heading_frame(rs.base_quat, rs.base_linvel)
    yaw_rate_world = quat_rotate(rs.base_quat, rs.gyro)[2]
    roll, pitch = roll_pitch(rs.base_quat)
    # the clock phase this action was meant for: the tick after the observation
    phase = clock_phase(cfg.clock, ms.tick + 1, rc.dt)
    standing_cmd = standing_command(cfg, cmd)
    stance = target_stance(cfg, phase, cmd)
    sign = jnp.where(stance, 1.0, -1.0)
    force_n = jnp.clip(rs.foot_force / (rc.mass * 9.81), 0.0, 1.0)
    speed2 = jnp.minimum(jnp.sum(rs.foot_linvel**2, axis=-1), 1.0)
    now_contact = contact(rs, rc)
    changed = jnp.any(now_contact != ms.last_contact)
    matches = jnp.all(now_contact == stance)
    fresh = ~ms.segment_rewarded | (clock_segment(cfg.clock, phase) != ms.segment)
    stepping = ~clock_gated(cfg, cmd)
    dq = rs.q - rc.default_q
    qd1, qd2 = ms.last_qd, ms.last_last_qd
    return {
        "lin_vel_tracking": jnp.exp(-jnp.sum((cmd[:2] - v_xy) ** 2) / cfg.tracking_sigma),
        "yaw_rate_tracking": jnp.exp(-((cmd[2] - yaw_rate_world) ** 2) / cfg.tracking_sigma),
        "lin_vel_z": rs.base_linvel[2] ** 2,
        "ang_vel_xy": (rs.gyro[0] ** 2 + rs.gyro[1] ** 2),
        "orientation": (roll**2 + pitch**2),
        "torque": (jnp.sqrt(jnp.sum(rs.tau**2)) + jnp.sum(jnp.abs(rs.tau))),
        "action_rate": jnp.sum((action - ms.last_action) ** 2),
        "stand_still": standing_cmd * jnp.sum(jnp.abs(dq)),
        "termination": done,
        "stance_contact": jnp.sum(sign * force_n),
        "swing_velocity": jnp.sum(-sign * speed2),
        "contact_force": jnp.sum(jnp.maximum(rs.foot_force - cfg.max_contact_force, 0.0)),
        # once per clock segment, when the feet change into the pattern it asks for: a step
        # taken on time. Paying every matching change would pay a chattering foot many times.
        "gait_phase": (changed & matches & fresh & stepping),
        "joint_vel_rate": (jnp.sum((rs.qd - qd1) ** 2) + jnp.sum((rs.qd - 2 * qd1 + qd2) ** 2)),
        "pose": jnp.sum(dq**2),
        "head_over_base": jnp.sum((rs.base_pos[:2] - rs.head_pos[:2]) ** 2),
        "base_height": (rs.base_pos[2] - cfg.base_height_target) ** 2,
        # metres closer than the threshold: graded where the feet-crossed termination (0.08 m)
        # is all or nothing
        "feet_separation": feet_could_cross(cfg, rc, rs)
        * jnp.maximum(cfg.feet_separation_min - feet_lateral_distance(rs), 0.0),
        # bounded at 3 m/s so a foot flung in a fall cannot dominate the return
        "feet_slip": jnp.sum(
            now_contact * jnp.minimum(jnp.sum(rs.foot_linvel[:, :2] ** 2, axis=-1), 9.0)
        ),
        # bounded at 2 so a push's kick (0.5 m/s) or a fall does not dominate the return
        "stand_drift": standing_cmd
        * jnp.minimum(jnp.sqrt(jnp.sum(v_xy**2) + 1e-12) + jnp.abs(yaw_rate_world), 2.0),
        # feet in the air when the command says stand (0, 1 or 2)
        "stand_feet_down": standing_cmd * jnp.sum(~now_contact),
        # left-right leg pairs touching (0-6)
        "self_contact": jnp.asarray(rs.self_contact, jnp.float32),
    }


def reward_terms(
    cfg: EnvConfig,
    rc: RobotConsts,
    rs: RobotState,
    ms: MdpState,
    action: jax.Array,
    done: jax.Array,
) -> dict[str, jax.Array]:
    """Each term times its weight: the weights are applied here, once."""
    raw = raw_terms(cfg, rc, rs, ms, action, done)
    return {k: getattr(cfg.rewards, k) * v for k, v in raw.items()}
