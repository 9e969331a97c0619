"""The paper's MDP, defined once: pure JAX functions over a robot-state structure.

Both physics backends (MJX for the GPU run, native MuJoCo for CPU) turn their physics state into a
`RobotState` and call these functions; nothing here knows which backend produced the state. All
functions work on a single environment; the backends `jax.vmap` them.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
from sim_bridge import box

# ----------------------------------------------------------------------------------------------
# Configuration


@dataclasses.dataclass(frozen=True)
class GaitClock:
    """Singh et al. 2022 periodic clock: one cycle = two steps, each double + single support."""

    double_support_s: float = 0.35
    single_support_s: float = 0.75

    @property
    def cycle_s(self) -> float:
        return 2.0 * (self.double_support_s + self.single_support_s)


# The paper's timing makes 1.1 s steps: 1.0 m/s would need 1.1 m steps, beyond the ~0.63 m a
# 0.86 m leg at 0.80 m base height can reach (2 * sqrt(0.86^2 - 0.80^2)). The shipped
# configuration shortens the cycle so every commanded speed is kinematically reachable
# (0.5 s steps -> 0.5 m at 1.0 m/s); the paper's clock stays selectable as `PAPER_CLOCK`.
PAPER_CLOCK = GaitClock(0.35, 0.75)
WALK_CLOCK = GaitClock(0.10, 0.40)


@dataclasses.dataclass(frozen=True)
class RewardWeights:
    """The paper's 17 terms (shared/reference/paper_*.tex §2.2), weights as published, and two
    of ours (`feet_separation`, `feet_slip`: 0 in the paper's configuration)."""

    lin_vel_tracking: float = 3.0
    yaw_rate_tracking: float = 3.0
    lin_vel_z: float = -2.0
    ang_vel_xy: float = -0.1
    orientation: float = -10.0
    torque: float = -0.0002
    action_rate: float = -0.01
    stand_still: float = -0.5
    termination: float = -1.0
    stance_contact: float = 0.02
    swing_velocity: float = 0.2
    contact_force: float = -0.01
    gait_phase: float = 1.0
    joint_vel_rate: float = -0.001
    pose: float = -0.4
    head_over_base: float = -2.0
    base_height: float = -100.0
    # not in the paper: a hinge on feet closer than about the standing width
    # (`EnvConfig.feet_separation_min`)
    feet_separation: float = 0.0
    # not in the paper: squared horizontal speed of a sole in contact (legged_gym's feet slip)
    feet_slip: float = 0.0


# The paper's weights on the two clock-indicator terms (0.02, 0.2) are too small to shape a gait
# against 3 + 3 of tracking: at 17M steps of the first run the feet chattered in and out of
# contact ~15 times a second and skated 0.3-0.4 m/s in stance (training/runs/reemc_walk_v1/
# changes.json). The shipped configuration raises them; `PAPER_REWARDS` stays selectable.
PAPER_REWARDS = RewardWeights()
# It also charges feet closer than about the standing width: at 140M steps every fall of
# reemc_walk_v1's grid was the feet-crossed termination, sidestepping while turning
# (changes.json).
# And it charges a sole that moves while in contact: at 278M steps three quarters of the stance
# slip at 1.0 m/s was the touchdown tick, the swing foot landing at 1-2.5 m/s (the swing term
# pays foot speed until the clock says stance).
WALK_REWARDS = dataclasses.replace(
    PAPER_REWARDS, stance_contact=0.5, swing_velocity=0.5, feet_separation=-10.0, feet_slip=-0.5
)
# share of each command axis drawn at an end of its range in the shipped configuration
WALK_CMD_EXTREME_PROB = 0.5


@dataclasses.dataclass(frozen=True)
class DomainRandomization:
    enabled: bool = True
    friction: tuple[float, float] = (0.5, 1.25)
    mass_scale: tuple[float, float] = (0.9, 1.1)  # every link
    base_mass_add_kg: tuple[float, float] = (-3.0, 5.0)  # payload / lumping error
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.8, 1.2)
    latency_substeps: tuple[int, int] = (0, 1)  # 0-5 ms before a new target acts
    push_interval_s: tuple[float, float] = (4.0, 8.0)
    push_velocity: float = 0.4  # m/s kick of the base in xy
    noise_gyro: float = box.TRAINING_NOISE["gyro"]
    noise_gravity: float = box.TRAINING_NOISE["gravity"]
    noise_q: float = box.TRAINING_NOISE["joint_pos"]
    noise_qd: float = box.TRAINING_NOISE["joint_vel"]
    # --- the robustness box (sim_bridge/box.py); the defaults are reemc_walk_v1's training
    # whole-robot mass drawn uniformly (kg): below the model's, every link is scaled down; above,
    # the rest is a payload on the base. None: `base_mass_add_kg` alone, as v1 trained.
    whole_mass_kg: tuple[float, float] | None = None
    # per joint, effort limit = URDF + t * (MJCF - URDF) with t drawn here; None: the MJCF's
    effort_blend: tuple[float, float] | None = None
    # per episode: the IMU frame rotated by up to this (deg, roll and pitch each, uniform)
    imu_tilt_deg: float = 0.0
    # per episode: every noise standard deviation above times a factor drawn here
    noise_scale: tuple[float, float] = (1.0, 1.0)


# Domain randomisation over the whole robustness box (sim_bridge/box.py, DESIGN.md §9), each
# axis a little wider than the box so its edges are inside what training saw, not on the rim.
_MASS = box.AXIS["mass_kg"]
BOX_DR = DomainRandomization(
    friction=(box.AXIS["friction"].lo - 0.05, box.AXIS["friction"].hi + 0.05),
    mass_scale=(0.95, 1.05),  # every link on its own, on top of the whole-robot mass
    base_mass_add_kg=(0.0, 0.0),
    whole_mass_kg=(_MASS.lo - 1.5, _MASS.hi + 1.5),
    kp_scale=(box.AXIS["kp_scale"].lo - 0.05, box.AXIS["kp_scale"].hi + 0.1),
    kd_scale=(box.AXIS["kd_scale"].lo - 0.05, box.AXIS["kd_scale"].hi + 0.1),
    effort_blend=(box.AXIS["effort_blend"].lo - 0.05, box.AXIS["effort_blend"].hi),
    # 2 control periods are 8 substeps of the MJCF's 5 ms; one more for margin (a test checks
    # this against the MJCF)
    latency_substeps=(0, 9),
    imu_tilt_deg=box.AXIS["imu_roll_deg"].hi + 0.5,
    noise_scale=(0.0, box.AXIS["noise_scale"].hi + 0.2),
    # 200 N for 0.2 s is 0.42-0.58 m/s on 96-69 kg, spread over 0.2 s; a kick is harsher
    push_velocity=0.5,
)
# commands change every 1-3 s in the box's training, sometimes to zero (cmd_zero_prob), often
# across the range (cmd_extreme_prob draws the ends)
BOX_CMD_CHANGE_S = (1.0, 3.0)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    clock: GaitClock = WALK_CLOCK
    rewards: RewardWeights = WALK_REWARDS
    dr: DomainRandomization = DomainRandomization()
    # command ranges (paper): vx, vy, yaw rate; scaling in the observation
    cmd_lower: tuple[float, float, float] = (-0.3, -0.3, -0.5)
    cmd_upper: tuple[float, float, float] = (1.0, 0.3, 0.5)
    cmd_obs_scale: tuple[float, float, float] = (2.0, 2.0, 0.25)
    yaw_rate_obs_scale: float = 0.25
    cmd_zero_prob: float = 0.1  # share of episodes/segments with a zero command
    cmd_axis_zero_prob: float = 0.25  # each axis zeroed independently
    # Each axis is set to one end of its range with this probability, before the zeroing above.
    # Uniform draws rarely land near a corner of the range (sidestep + turn + full speed), where
    # reemc_walk_v1 at 140M steps fell and tracked worst (changes.json). The paper samples
    # uniformly: 0.
    cmd_extreme_prob: float = 0.0
    cmd_resample_s: float = 10.0
    # commands change after a random time drawn here (s), anywhere in the episode; None: every
    # `cmd_resample_s` on the dot (reemc_walk_v1)
    cmd_change_s: tuple[float, float] | None = None
    episode_s: float = 20.0
    tracking_sigma: float = 0.05  # docs/ARCHITECTURE.md 3b; legged_gym-style code uses 0.25
    base_height_target: float = 0.8
    min_base_height: float = 0.7
    max_tilt_rad: float = 0.8
    joint_limit_margin: float = 0.05
    min_feet_distance: float = 0.08  # lateral, heading frame: below, the feet would collide
    # lateral distance of the sole sites below which `feet_separation` charges: 1 cm inside the
    # standing width (0.15 m), 2 cm before the soles' boxes touch (0.12 m; both from reemc.xml,
    # checked by a test)
    feet_separation_min: float = 0.14
    max_contact_force: float = 1500.0
    stand_still_threshold: float = 0.1
    # At a zero command (norm < stand_still_threshold) the clock's schedule asks for both feet in
    # stance and pays no gait-phase reward: otherwise the clock rewards stepping in place, and a
    # robot marching on the spot drifts (0.53 m in 20 s at 55M steps, reemc_walk_v1 changes.json;
    # shared/reference/peer_systems.md §3.9). The observation's clock keeps running either way,
    # so the node needs nothing new. The paper's configuration has no such gate.
    stand_at_zero_command: bool = True
    init_joint_noise: float = 0.05
    # action = default + scale * tanh(loc); per joint (hip yaw, roll, pitch, knee, ankle p, r)
    action_scale: tuple[float, ...] = (0.25, 0.25, 0.5, 0.6, 0.4, 0.25) * 2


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


# ----------------------------------------------------------------------------------------------
# Geometry helpers


def quat_rotate_inverse(quat_wxyz: jax.Array, v: jax.Array) -> jax.Array:
    """R(q)^T v: a world vector expressed in the body frame."""
    w, xyz = quat_wxyz[0], quat_wxyz[1:]
    t = 2.0 * jnp.cross(xyz, v)
    return v - w * t + jnp.cross(xyz, t)


def quat_rotate(quat_wxyz: jax.Array, v: jax.Array) -> jax.Array:
    w, xyz = quat_wxyz[0], quat_wxyz[1:]
    t = 2.0 * jnp.cross(xyz, v)
    return v + w * t + jnp.cross(xyz, t)


def projected_gravity(quat_wxyz: jax.Array) -> jax.Array:
    return quat_rotate_inverse(quat_wxyz, jnp.array([0.0, 0.0, -1.0]))


def roll_pitch(quat_wxyz: jax.Array) -> tuple[jax.Array, jax.Array]:
    w, x, y, z = quat_wxyz
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    return roll, pitch


def yaw(quat_wxyz: jax.Array) -> jax.Array:
    w, x, y, z = quat_wxyz
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def heading_frame(quat_wxyz: jax.Array, v_world: jax.Array) -> jax.Array:
    """A world vector's xy in the yaw-only (heading) frame of the base."""
    psi = yaw(quat_wxyz)
    c, s = jnp.cos(psi), jnp.sin(psi)
    return jnp.array([c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1]])


# ----------------------------------------------------------------------------------------------
# Gait clock


def clock_phase(clock: GaitClock, tick: jax.Array, dt: float) -> jax.Array:
    """phi in [0, 1): ticks since the episode began, in cycles."""
    return jnp.mod(tick * dt / clock.cycle_s, 1.0)


def clock_inputs(phase: jax.Array) -> jax.Array:
    return jnp.stack([jnp.sin(2 * jnp.pi * phase), jnp.cos(2 * jnp.pi * phase)])


def clock_segment(clock: GaitClock, phase: jax.Array) -> jax.Array:
    """0 double support, 1 left swing, 2 double support, 3 right swing."""
    d = clock.double_support_s / clock.cycle_s
    return jnp.searchsorted(jnp.array([d, 0.5, 0.5 + d]), phase, side="right").astype(jnp.int32)


def desired_stance(clock: GaitClock, phase: jax.Array) -> jax.Array:
    """(left, right) should be on the ground: [0,d) both, [d,.5) left swings, [.5,.5+d) both,
    [.5+d,1) right swings; d = double support share of the cycle."""
    d = clock.double_support_s / clock.cycle_s
    left_swing = (phase >= d) & (phase < 0.5)
    right_swing = phase >= 0.5 + d
    return jnp.stack([~left_swing, ~right_swing])


def standing_command(cfg: EnvConfig, command: jax.Array) -> jax.Array:
    """The paper's "normalised velocity command below 0.1": the robot is asked to stand."""
    return jnp.linalg.norm(command) < cfg.stand_still_threshold


def clock_gated(cfg: EnvConfig, command: jax.Array) -> jax.Array:
    """The rewards stop asking for steps: a standing command with `stand_at_zero_command`."""
    return cfg.stand_at_zero_command & standing_command(cfg, command)


def target_stance(cfg: EnvConfig, phase: jax.Array, command: jax.Array) -> jax.Array:
    """(left, right) the rewards ask to be on the ground: the clock's schedule, or both feet
    while the clock is gated."""
    return desired_stance(cfg.clock, phase) | clock_gated(cfg, command)


# ----------------------------------------------------------------------------------------------
# Commands


def sample_command(cfg: EnvConfig, rng: jax.Array) -> jax.Array:
    k1, k2, k3 = jax.random.split(rng, 3)
    # separate keys for the ends, so k1-k3 (and every draw with cmd_extreme_prob 0) stay as before
    k4, k5 = jax.random.split(jax.random.fold_in(rng, 1))
    lo, hi = jnp.array(cfg.cmd_lower), jnp.array(cfg.cmd_upper)
    cmd = jax.random.uniform(k1, (3,), minval=lo, maxval=hi)
    end = jnp.where(jax.random.uniform(k4, (3,)) < 0.5, lo, hi)
    cmd = jnp.where(jax.random.uniform(k5, (3,)) < cfg.cmd_extreme_prob, end, cmd)
    cmd = jnp.where(jax.random.uniform(k2, (3,)) < cfg.cmd_axis_zero_prob, 0.0, cmd)
    return jnp.where(jax.random.uniform(k3) < cfg.cmd_zero_prob, jnp.zeros(3), cmd)


# ----------------------------------------------------------------------------------------------
# Observation


def observation(
    cfg: EnvConfig, rc: RobotConsts, rs: RobotState, ms: MdpState, noise_rng: jax.Array | None
) -> jax.Array:
    """The 45-dim observation, in the contract's segment order and scaling."""
    # what an IMU mounted as `ms.imu_quat` in the base frame reports, in its own frame
    gyro = quat_rotate_inverse(ms.imu_quat, rs.gyro)
    grav = quat_rotate_inverse(ms.imu_quat, projected_gravity(rs.base_quat))
    q, qd = rs.q, rs.qd
    if noise_rng is not None and cfg.dr.enabled:
        k = jax.random.split(noise_rng, 4)
        f = ms.noise_scale
        gyro = gyro + f * cfg.dr.noise_gyro * jax.random.normal(k[0], (3,))
        grav = grav + f * cfg.dr.noise_gravity * jax.random.normal(k[1], (3,))
        q = q + f * cfg.dr.noise_q * jax.random.normal(k[2], q.shape)
        qd = qd + f * cfg.dr.noise_qd * jax.random.normal(k[3], qd.shape)
    phase = clock_phase(cfg.clock, ms.tick, rc.dt)
    return jnp.concatenate(
        [
            cfg.yaw_rate_obs_scale * gyro[2:3],
            grav,
            ms.command * jnp.array(cfg.cmd_obs_scale),
            q - rc.default_q,
            qd,
            ms.last_action,
            clock_inputs(phase),
        ]
    )


def action_to_target(rc: RobotConsts, action: jax.Array) -> jax.Array:
    """a = tanh(loc) in [-1, 1] -> joint position target, clamped to the joint range."""
    return jnp.clip(rc.default_q + rc.action_scale * action, rc.lower, rc.upper)


# ----------------------------------------------------------------------------------------------
# Termination and rewards


def feet_lateral_distance(rs: RobotState) -> jax.Array:
    """Left foot minus right foot, sideways in the heading frame (positive: not crossed)."""
    return heading_frame(rs.base_quat, rs.foot_pos[0] - rs.foot_pos[1])[1]


def termination_reasons(cfg: EnvConfig, rc: RobotConsts, rs: RobotState) -> dict[str, jax.Array]:
    """Each condition that ends an episode, by name (the evaluator reports which one fired)."""
    grav = projected_gravity(rs.base_quat)
    sep = feet_lateral_distance(rs)
    return {
        "base_too_low": rs.base_pos[2] < cfg.min_base_height,
        "tilted": grav[2] > -jnp.cos(cfg.max_tilt_rad),
        "joint_limits": jnp.any(
            (rs.q < rc.lower - cfg.joint_limit_margin) | (rs.q > rc.upper + cfg.joint_limit_margin)
        ),
        "feet_crossed": sep < cfg.min_feet_distance,
        "non_finite": ~jnp.all(jnp.isfinite(rs.q)) | ~jnp.all(jnp.isfinite(rs.base_pos)),
    }


def terminated(cfg: EnvConfig, rc: RobotConsts, rs: RobotState) -> jax.Array:
    return jnp.any(jnp.stack(list(termination_reasons(cfg, rc, rs).values())))


def contact(rs: RobotState, rc: RobotConsts) -> jax.Array:
    """Measured foot contact: more than 5 % of body weight on the sole."""
    return rs.foot_force > 0.05 * rc.mass * 9.81


def reward_terms(
    cfg: EnvConfig,
    rc: RobotConsts,
    rs: RobotState,
    ms: MdpState,
    action: jax.Array,
    done: jax.Array,
) -> dict[str, jax.Array]:
    """Each reward term (`RewardWeights`), already multiplied by its weight. `ms` is the state the
    action was chosen in (its command, clock tick and previous action)."""
    w = cfg.rewards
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
        "lin_vel_tracking": w.lin_vel_tracking
        * jnp.exp(-jnp.sum((cmd[:2] - v_xy) ** 2) / cfg.tracking_sigma),
        "yaw_rate_tracking": w.yaw_rate_tracking
        * jnp.exp(-((cmd[2] - yaw_rate_world) ** 2) / cfg.tracking_sigma),
        "lin_vel_z": w.lin_vel_z * rs.base_linvel[2] ** 2,
        "ang_vel_xy": w.ang_vel_xy * (rs.gyro[0] ** 2 + rs.gyro[1] ** 2),
        "orientation": w.orientation * (roll**2 + pitch**2),
        "torque": w.torque * (jnp.sqrt(jnp.sum(rs.tau**2)) + jnp.sum(jnp.abs(rs.tau))),
        "action_rate": w.action_rate * jnp.sum((action - ms.last_action) ** 2),
        "stand_still": w.stand_still * standing_cmd * jnp.sum(jnp.abs(dq)),
        "termination": w.termination * done,
        "stance_contact": w.stance_contact * jnp.sum(sign * force_n),
        "swing_velocity": w.swing_velocity * jnp.sum(-sign * speed2),
        "contact_force": w.contact_force
        * jnp.sum(jnp.maximum(rs.foot_force - cfg.max_contact_force, 0.0)),
        # once per clock segment, when the feet change into the pattern it asks for: a step
        # taken on time. Paying every matching change would pay a chattering foot many times.
        "gait_phase": w.gait_phase * (changed & matches & fresh & stepping),
        "joint_vel_rate": w.joint_vel_rate
        * (jnp.sum((rs.qd - qd1) ** 2) + jnp.sum((rs.qd - 2 * qd1 + qd2) ** 2)),
        "pose": w.pose * jnp.sum(dq**2),
        "head_over_base": w.head_over_base * jnp.sum((rs.base_pos[:2] - rs.head_pos[:2]) ** 2),
        "base_height": w.base_height * (rs.base_pos[2] - cfg.base_height_target) ** 2,
        # metres closer than the threshold: graded where the feet-crossed termination (0.08 m)
        # is all or nothing
        "feet_separation": w.feet_separation
        * jnp.maximum(cfg.feet_separation_min - feet_lateral_distance(rs), 0.0),
        # bounded at 3 m/s so a foot flung in a fall cannot dominate the return
        "feet_slip": w.feet_slip
        * jnp.sum(now_contact * jnp.minimum(jnp.sum(rs.foot_linvel[:, :2] ** 2, axis=-1), 9.0)),
    }


class PhysicsSample(NamedTuple):
    """One draw of the randomised physics parameters; each backend applies it to its model."""

    friction: jax.Array  # () floor-foot sliding friction
    mass_scale: jax.Array  # (nbody,) body 0 (world) stays 1
    base_mass_add: jax.Array  # () kg on base_link
    kp_scale: jax.Array  # (nu,)
    kd_scale: jax.Array  # (nu,)
    effort_blend: jax.Array  # (nu,) 0 = the URDF's effort limit, 1 = the MJCF's


def sample_physics(
    cfg: EnvConfig, nbody: int, nu: int, rng: jax.Array, model_mass: float = 0.0
) -> PhysicsSample:
    """One draw. `model_mass` (the MJCF's whole-robot mass) is needed with `whole_mass_kg`."""
    dr = cfg.dr
    k = jax.random.split(rng, 5)
    # keys of the box's axes apart, so every draw of a v1 configuration stays as it was
    kb = jax.random.split(jax.random.fold_in(rng, 11), 2)

    def u(key: jax.Array, rng_: tuple[float, float], shape: tuple[int, ...] = ()) -> jax.Array:
        return jax.random.uniform(key, shape, minval=rng_[0], maxval=rng_[1])

    mass_scale = u(k[1], dr.mass_scale, (nbody,)).at[0].set(1.0)
    base_add = u(k[2], dr.base_mass_add_kg)
    if dr.whole_mass_kg is not None:
        assert model_mass > 0.0, "whole_mass_kg needs the model's mass"
        total = u(kb[0], dr.whole_mass_kg)
        mass_scale = mass_scale * jnp.minimum(total / model_mass, 1.0)
        mass_scale = mass_scale.at[0].set(1.0)
        base_add = base_add + jnp.maximum(total - model_mass, 0.0)
    blend = jnp.ones((nu,)) if dr.effort_blend is None else u(kb[1], dr.effort_blend, (nu,))
    return PhysicsSample(
        friction=u(k[0], dr.friction),
        mass_scale=mass_scale,
        base_mass_add=base_add,
        kp_scale=u(k[3], dr.kp_scale, (nu,)),
        kd_scale=u(k[4], dr.kd_scale, (nu,)),
        effort_blend=blend,
    )


def imu_mount(cfg: EnvConfig, rng: jax.Array) -> jax.Array:
    """A per-episode IMU mounting error: roll and pitch each uniform in +-imu_tilt_deg."""
    lim = jnp.deg2rad(cfg.dr.imu_tilt_deg) * cfg.dr.enabled
    r, p = jax.random.uniform(rng, (2,), minval=-1.0, maxval=1.0) * lim
    return quat_from_rpy(r, p, jnp.zeros(()))


def quat_from_rpy(roll: jax.Array, pitch: jax.Array, yaw_: jax.Array) -> jax.Array:
    """w x y z of R = Rz(yaw) Ry(pitch) Rx(roll) (ROS's fixed-axis rpy)."""
    cr, sr = jnp.cos(roll / 2), jnp.sin(roll / 2)
    cp, sp = jnp.cos(pitch / 2), jnp.sin(pitch / 2)
    cy, sy = jnp.cos(yaw_ / 2), jnp.sin(yaw_ / 2)
    return jnp.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def _next_command_tick(
    cfg: EnvConfig, rc: RobotConsts, tick: jax.Array, rng: jax.Array
) -> jax.Array:
    if cfg.cmd_change_s is None:
        return tick + int(round(cfg.cmd_resample_s / rc.dt))
    lo, hi = cfg.cmd_change_s
    gap = jax.random.uniform(rng, minval=lo / rc.dt, maxval=hi / rc.dt)
    return tick + jnp.maximum(gap.astype(jnp.int32), 1)


REWARD_NAMES = tuple(f.name for f in dataclasses.fields(RewardWeights))


# ----------------------------------------------------------------------------------------------
# Episode logic shared by both backends


def reset_mdp(cfg: EnvConfig, rc: RobotConsts, rs: RobotState, rng: jax.Array) -> MdpState:
    k_cmd, k_push, k_next = jax.random.split(rng, 3)
    k_imu, k_noise, k_change = jax.random.split(jax.random.fold_in(rng, 7), 3)
    noise_lo, noise_hi = cfg.dr.noise_scale
    return MdpState(
        command=sample_command(cfg, k_cmd),
        tick=jnp.zeros((), jnp.int32),
        last_action=jnp.zeros_like(rc.default_q),
        last_qd=rs.qd,
        last_last_qd=rs.qd,
        last_contact=contact(rs, rc),
        segment=jnp.zeros((), jnp.int32),
        segment_rewarded=jnp.ones((), bool),  # standing still in double support earns nothing
        next_push_tick=_next_push(cfg, rc, jnp.zeros((), jnp.int32), k_push),
        rng=k_next,
        imu_quat=imu_mount(cfg, k_imu),
        noise_scale=jax.random.uniform(k_noise, minval=noise_lo, maxval=noise_hi),
        next_cmd_tick=_next_command_tick(cfg, rc, jnp.zeros((), jnp.int32), k_change),
    )


def _next_push(cfg: EnvConfig, rc: RobotConsts, tick: jax.Array, rng: jax.Array) -> jax.Array:
    lo, hi = cfg.dr.push_interval_s
    gap = jax.random.uniform(rng, minval=lo / rc.dt, maxval=hi / rc.dt)
    return tick + gap.astype(jnp.int32)


class StepOut(NamedTuple):
    ms: MdpState
    obs: jax.Array
    reward: jax.Array
    terms: dict[str, jax.Array]
    done: jax.Array  # terminated (falls etc.)
    truncated: jax.Array  # episode time limit
    push: jax.Array  # (2,) base xy velocity kick to apply before the next period (0 if none)


def step_mdp(
    cfg: EnvConfig, rc: RobotConsts, rs: RobotState, ms: MdpState, action: jax.Array
) -> StepOut:
    """After the physics ran one control period with `action`: rewards, termination, the next
    MDP state and observation. Resets are the backend's job (it owns the physics state)."""
    done = terminated(cfg, rc, rs)
    terms = reward_terms(cfg, rc, rs, ms, action, done)
    reward = sum(terms.values())
    tick = ms.tick + 1
    phase = clock_phase(cfg.clock, tick, rc.dt)
    seg = clock_segment(cfg.clock, phase)
    paid = (seg == ms.segment) & ms.segment_rewarded
    rng, k_cmd, k_noise, k_push, k_dir = jax.random.split(ms.rng, 5)
    if cfg.cmd_change_s is None:
        resample = jnp.mod(tick, int(round(cfg.cmd_resample_s / rc.dt))) == 0
    else:
        resample = tick >= ms.next_cmd_tick
    command = jnp.where(resample, sample_command(cfg, k_cmd), ms.command)
    next_cmd = jnp.where(
        resample,
        _next_command_tick(cfg, rc, tick, jax.random.fold_in(k_cmd, 3)),
        ms.next_cmd_tick,
    )
    do_push = cfg.dr.enabled & (tick >= ms.next_push_tick)
    ang = jax.random.uniform(k_dir, minval=0.0, maxval=2 * jnp.pi)
    push = do_push * cfg.dr.push_velocity * jnp.array([jnp.cos(ang), jnp.sin(ang)])
    next_push = jnp.where(do_push, _next_push(cfg, rc, tick, k_push), ms.next_push_tick)
    new_ms = MdpState(
        command=command,
        tick=tick,
        last_action=action,
        last_qd=rs.qd,
        last_last_qd=ms.last_qd,
        last_contact=contact(rs, rc),
        segment=seg,
        segment_rewarded=paid | (terms["gait_phase"] != 0),
        next_push_tick=next_push,
        rng=rng,
        imu_quat=ms.imu_quat,
        noise_scale=ms.noise_scale,
        next_cmd_tick=next_cmd,
    )
    obs = observation(cfg, rc, rs, new_ms, k_noise)
    truncated = tick >= int(round(cfg.episode_s / rc.dt))
    return StepOut(new_ms, obs, reward, terms, done, truncated & ~done, push)
