"""What the MDP works on: robot facts, the physics state it sees, its own memory, and the
observation layout."""

from __future__ import annotations

from typing import NamedTuple

import jax

OBS_SEGMENTS: tuple[tuple[str, int], ...] = (
    ("yaw_rate", 1),
    ("projected_gravity", 3),
    ("command", 3),
    ("joint_pos", 12),
    ("joint_vel", 12),
    ("last_action", 12),
    ("clock", 2),
)


OBS_SIZE = sum(n for _, n in OBS_SEGMENTS)
OBS_SLICES: dict[str, slice] = {}
_o = 0
for _name, _n in OBS_SEGMENTS:
    OBS_SLICES[_name] = slice(_o, _o + _n)
    _o += _n


class RobotConsts(NamedTuple):
    """Robot facts the MDP needs (from `robot.Robot`), as arrays."""

    default_q: jax.Array
    lower: jax.Array
    upper: jax.Array
    action_scale: jax.Array
    mass: float
    dt: float
    sole_length: float  # m, heel to toe (`robot.sole_length`, from the MJCF)


class RobotState(NamedTuple):
    """What the MDP sees of the physics after a control period (one environment)."""

    base_pos: jax.Array  # (3,) world
    base_quat: jax.Array  # (4,) w x y z, base in world
    base_linvel: jax.Array  # (3,) world
    gyro: jax.Array  # (3,) base frame
    q: jax.Array  # (12,) policy order
    qd: jax.Array  # (12,)
    tau: jax.Array  # (12,) actuator torques
    foot_force: jax.Array  # (2,) ground normal force on left, right sole (N, >= 0)
    foot_linvel: jax.Array  # (2, 3) world
    foot_pos: jax.Array  # (2, 3) world
    head_pos: jax.Array  # (3,) world
    # left-right leg pairs in contact this period (the MJCF's self_* contact sensors; 0 for a
    # model without them)
    self_contact: jax.Array | float = 0.0  # ()


class MdpState(NamedTuple):
    """The MDP's own memory between control periods (one environment)."""

    command: jax.Array  # (3,)
    tick: jax.Array  # int32, control ticks since the episode began
    last_action: jax.Array  # (12,) a = tanh(loc)
    last_qd: jax.Array  # (12,)
    last_last_qd: jax.Array  # (12,)
    last_contact: jax.Array  # (2,) bool, measured
    segment: jax.Array  # int32, clock segment (0 double, 1 left swing, 2 double, 3 right swing)
    segment_rewarded: jax.Array  # bool, this segment's gait-phase reward was paid
    next_push_tick: jax.Array  # int32
    rng: jax.Array
    # per-episode sensor differences (the box): IMU frame in the base frame, noise factor
    imu_quat: jax.Array  # (4,) w x y z
    noise_scale: jax.Array  # ()
    next_cmd_tick: jax.Array  # int32, when `cmd_change_s` is set
    # per-episode encoder offsets: each joint reads its angle shifted by this (rad), as the
    # bridge's variants' `encoder_offsets` do (`DomainRandomization.encoder_offset_rad`)
    q_offset: jax.Array | float = 0.0  # (12,) or 0
