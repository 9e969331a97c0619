"""The paper's MDP, defined once: pure JAX functions over a robot-state structure.

Both physics backends (MJX for the GPU run, native MuJoCo for CPU) turn their physics state into a
`RobotState` and call these functions; nothing here knows which backend produced the state. All
functions work on a single environment; the backends `jax.vmap` them.

Its parts live beside it, each in a file named after it: the configuration (`env_config`), the
state types and observation layout (`mdp_types`), the gait clock (`gait_clock`), the reward
terms (`rewards`) and frame helpers (`geometry`). This module holds commands, observation,
termination, physics draws and the episode step, and re-exports the parts' names so callers
write `mdp.EnvConfig`, `mdp.clock_phase`, `mdp.reward_terms`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from reemc_train import box_draw
from reemc_train.env_config import BOX_ADR_DR as BOX_ADR_DR
from reemc_train.env_config import BOX_CMD_CHANGE_S as BOX_CMD_CHANGE_S
from reemc_train.env_config import BOX_DR as BOX_DR
from reemc_train.env_config import BOX_MIXTURE_DR as BOX_MIXTURE_DR
from reemc_train.env_config import PAPER_CLOCK as PAPER_CLOCK
from reemc_train.env_config import PAPER_REWARDS as PAPER_REWARDS
from reemc_train.env_config import WALK_CLOCK as WALK_CLOCK
from reemc_train.env_config import WALK_CMD_EXTREME_PROB as WALK_CMD_EXTREME_PROB
from reemc_train.env_config import WALK_REWARDS as WALK_REWARDS
from reemc_train.env_config import DomainRandomization as DomainRandomization
from reemc_train.env_config import EnvConfig as EnvConfig
from reemc_train.env_config import GaitClock as GaitClock
from reemc_train.env_config import RewardWeights as RewardWeights
from reemc_train.gait_clock import clock_gated as clock_gated
from reemc_train.gait_clock import clock_inputs as clock_inputs
from reemc_train.gait_clock import clock_phase as clock_phase
from reemc_train.gait_clock import clock_segment as clock_segment
from reemc_train.gait_clock import desired_stance as desired_stance
from reemc_train.gait_clock import standing_command as standing_command
from reemc_train.gait_clock import target_stance as target_stance
from reemc_train.geometry import heading_frame as heading_frame
from reemc_train.geometry import projected_gravity as projected_gravity
from reemc_train.geometry import quat_from_rpy as quat_from_rpy
from reemc_train.geometry import quat_rotate as quat_rotate
from reemc_train.geometry import quat_rotate_inverse as quat_rotate_inverse
from reemc_train.geometry import roll_pitch as roll_pitch
from reemc_train.geometry import yaw as yaw
from reemc_train.mdp_types import OBS_SEGMENTS as OBS_SEGMENTS
from reemc_train.mdp_types import OBS_SIZE as OBS_SIZE
from reemc_train.mdp_types import OBS_SLICES as OBS_SLICES
from reemc_train.mdp_types import MdpState as MdpState
from reemc_train.mdp_types import RobotConsts as RobotConsts
from reemc_train.mdp_types import RobotState as RobotState
from reemc_train.rewards import REWARD_NAMES as REWARD_NAMES
from reemc_train.rewards import contact as contact
from reemc_train.rewards import feet_could_cross as feet_could_cross
from reemc_train.rewards import feet_lateral_distance as feet_lateral_distance
from reemc_train.rewards import raw_terms as raw_terms
from reemc_train.rewards import reward_terms as reward_terms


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


def observation(
    cfg: EnvConfig, rc: RobotConsts, rs: RobotState, ms: MdpState, noise_rng: jax.Array | None
) -> jax.Array:
    """The 45-dim observation, in the contract's segment order and scaling."""
    # what an IMU mounted as `ms.imu_quat` in the base frame reports, in its own frame
    gyro = quat_rotate_inverse(ms.imu_quat, rs.gyro)
    grav = quat_rotate_inverse(ms.imu_quat, projected_gravity(rs.base_quat))
    q, qd = rs.q + ms.q_offset, rs.qd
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
        "feet_crossed": (sep < cfg.min_feet_distance) & feet_could_cross(cfg, rc, rs),
        "non_finite": ~jnp.all(jnp.isfinite(rs.q)) | ~jnp.all(jnp.isfinite(rs.base_pos)),
    }


def terminated(cfg: EnvConfig, rc: RobotConsts, rs: RobotState) -> jax.Array:
    return jnp.any(jnp.stack(list(termination_reasons(cfg, rc, rs).values())))


class PhysicsSample(NamedTuple):
    """One draw of the randomised physics parameters; each backend applies it to its model."""

    friction: jax.Array  # () floor-foot sliding friction
    mass_scale: jax.Array  # (nbody,) body 0 (world) stays 1
    base_mass_add: jax.Array  # () kg on base_link
    kp_scale: jax.Array  # (nu,)
    kd_scale: jax.Array  # (nu,)
    effort_blend: jax.Array  # (nu,) 0 = the URDF's effort limit, 1 = the MJCF's
    damping_scale: jax.Array  # (nu,) joint damping / the MJCF's
    armature_scale: jax.Array  # (nu,)
    frictionloss: jax.Array  # (nu,) N m


def box_uniform(
    dr: DomainRandomization,
    key: jax.Array,
    rng_: tuple[float, float],
    nominal: float,
    shape: tuple[int, ...] = (),
) -> jax.Array:
    """A uniform draw from a box axis's range: the whole of it with `dr.box_full_prob`, else
    its inner part around `nominal` (one choice per call, shared by a per-joint array)."""
    lo, hi = rng_
    if dr.box_full_prob >= 1.0:  # the very draw of configurations before the inner box
        return jax.random.uniform(key, shape, minval=lo, maxval=hi)
    k_wide, k_val = jax.random.split(key)
    s = jnp.where(jax.random.uniform(k_wide) < dr.box_full_prob, 1.0, dr.box_inner)
    return jax.random.uniform(
        k_val, shape, minval=nominal + s * (lo - nominal), maxval=nominal + s * (hi - nominal)
    )


def _drive(dr: DomainRandomization, nu: int, rng: jax.Array) -> tuple[jax.Array, ...]:
    """Joint damping and armature factors and friction loss (keys apart from every other draw)."""
    k = jax.random.split(jax.random.fold_in(rng, 23), 3)

    def u(key: jax.Array, r: tuple[float, float] | None, none: float) -> jax.Array:
        if r is None:
            return jnp.full((nu,), none)
        return jax.random.uniform(key, (nu,), minval=r[0], maxval=r[1])

    return (
        u(k[0], dr.joint_damping_scale, 1.0),
        u(k[1], dr.armature_scale, 1.0),
        u(k[2], dr.frictionloss_nm, 0.0),
    )


def _mass_split(total: jax.Array, model_mass: float, mass_scale: jax.Array, base_add: jax.Array):
    """A whole-robot mass: below the model's every link scaled, above it a payload on the base."""
    mass_scale = (mass_scale * jnp.minimum(total / model_mass, 1.0)).at[0].set(1.0)
    return mass_scale, base_add + jnp.maximum(total - model_mass, 0.0)


def sample_physics_scenario(
    cfg: EnvConfig, nbody: int, nu: int, rng: jax.Array, model_mass: float, p: jax.Array
) -> PhysicsSample:
    """One draw of the physics axes at a scenario's positions `p` (`box_draw`)."""
    dr = cfg.dr
    rg = box_draw.training_ranges(dr, model_mass)
    k = jax.random.split(jax.random.fold_in(rng, 31), 4)
    mass_scale = (
        jax.random.uniform(k[0], (nbody,), minval=dr.mass_scale[0], maxval=dr.mass_scale[1])
        .at[0]
        .set(1.0)
    )
    mass_scale, base_add = _mass_split(
        box_draw.value(rg, p[box_draw.IDX["mass_kg"]], "mass_kg"),
        model_mass,
        mass_scale,
        jnp.zeros(()),
    )
    damping, armature, frictionloss = _drive(dr, nu, rng)
    return PhysicsSample(
        friction=box_draw.value(rg, p[box_draw.IDX["friction"]], "friction"),
        mass_scale=mass_scale,
        base_mass_add=base_add,
        kp_scale=box_draw.per_joint(rg, p, "kp_scale", k[1], nu),
        kd_scale=box_draw.per_joint(rg, p, "kd_scale", k[2], nu),
        effort_blend=box_draw.per_joint(rg, p, "effort_blend", k[3], nu),
        damping_scale=damping,
        armature_scale=armature,
        frictionloss=frictionloss,
    )


def sample_physics(
    cfg: EnvConfig, nbody: int, nu: int, rng: jax.Array, model_mass: float = 0.0
) -> PhysicsSample:
    """One draw. `model_mass` (the MJCF's whole-robot mass) is needed with `whole_mass_kg`.
    With `box_draw` "mixture" (or "adr" outside its curriculum) the axes follow one scenario
    drawn from `rng` (`physics_scenario`)."""
    dr = cfg.dr
    # without the curriculum's scenario (the evaluator's DR-on draws of a policy trained so),
    # an "adr" configuration draws as the mixture: the curriculum's state lives in its run
    if dr.follows_scenarios():
        p = physics_scenario(cfg, rng, model_mass)
        return sample_physics_scenario(cfg, nbody, nu, rng, model_mass, p)
    k = jax.random.split(rng, 5)
    # keys of the box's axes apart, so every draw of a v1 configuration stays as it was
    kb = jax.random.split(jax.random.fold_in(rng, 11), 2)

    def u(key: jax.Array, rng_: tuple[float, float], shape: tuple[int, ...] = ()) -> jax.Array:
        return jax.random.uniform(key, shape, minval=rng_[0], maxval=rng_[1])

    def b(key: jax.Array, rng_: tuple[float, float], shape: tuple[int, ...] = ()) -> jax.Array:
        return box_uniform(dr, key, rng_, 1.0, shape)  # nominal 1: scales, blend, friction

    mass_scale = u(k[1], dr.mass_scale, (nbody,)).at[0].set(1.0)
    base_add = u(k[2], dr.base_mass_add_kg)
    if dr.whole_mass_kg is not None:
        assert model_mass > 0.0, "whole_mass_kg needs the model's mass"
        total = box_uniform(dr, kb[0], dr.whole_mass_kg, model_mass)
        mass_scale, base_add = _mass_split(total, model_mass, mass_scale, base_add)
    blend = jnp.ones((nu,)) if dr.effort_blend is None else b(kb[1], dr.effort_blend, (nu,))
    damping, armature, frictionloss = _drive(dr, nu, rng)
    return PhysicsSample(
        friction=b(k[0], dr.friction),
        mass_scale=mass_scale,
        base_mass_add=base_add,
        kp_scale=b(k[3], dr.kp_scale, (nu,)),
        kd_scale=b(k[4], dr.kd_scale, (nu,)),
        effort_blend=blend,
        damping_scale=damping,
        armature_scale=armature,
        frictionloss=frictionloss,
    )


def physics_scenario(cfg: EnvConfig, rng: jax.Array, model_mass: float) -> jax.Array:
    """The scenario a physics draw from `rng` follows (`box_draw`); the backends give the same
    one to the per-episode draws of the envs on that variant."""
    rg = box_draw.training_ranges(cfg.dr, model_mass)
    return box_draw.scenario(cfg.dr, rg, jax.random.fold_in(rng, 29))


def _mixture(dr: DomainRandomization, scenario: jax.Array | None) -> bool:
    """The per-episode axes follow the env's scenario (a mixture's or the curriculum's)."""
    return dr.follows_scenarios() and scenario is not None


def _scenario_jitter(key: jax.Array, p: jax.Array) -> jax.Array:
    """An episode's position near its variant's (a scenario is not one exact point)."""
    j = box_draw.JOINT_JITTER
    return jnp.clip(p + jax.random.uniform(key, p.shape, minval=-j, maxval=j), -1.0, 1.0)


def imu_mount(cfg: EnvConfig, rng: jax.Array, scenario: jax.Array | None = None) -> jax.Array:
    """A per-episode IMU mounting error: roll and pitch each uniform in +-imu_tilt_deg (or at
    the scenario's positions)."""
    if _mixture(cfg.dr, scenario):
        assert scenario is not None
        rg = box_draw.training_ranges(cfg.dr, 1.0)
        p = _scenario_jitter(rng, scenario)
        r = jnp.deg2rad(box_draw.value(rg, p[box_draw.IDX["imu_roll_deg"]], "imu_roll_deg"))
        pt = jnp.deg2rad(box_draw.value(rg, p[box_draw.IDX["imu_pitch_deg"]], "imu_pitch_deg"))
        return quat_from_rpy(r, pt, jnp.zeros(()))
    lim = jnp.deg2rad(cfg.dr.imu_tilt_deg) * cfg.dr.enabled
    r, p = box_uniform(cfg.dr, rng, (-1.0, 1.0), 0.0, (2,)) * lim
    return quat_from_rpy(r, p, jnp.zeros(()))


def latency_draw(
    dr: DomainRandomization, key: jax.Array, scenario: jax.Array | None = None
) -> jax.Array:
    """Substeps of latency for an episode (inner box: toward 0, the nominal; or at the
    scenario's position)."""
    if _mixture(dr, scenario):
        assert scenario is not None
        rg = box_draw.training_ranges(dr, 1.0)
        p = _scenario_jitter(key, scenario)[box_draw.IDX["latency_periods"]]
        return jnp.floor(box_draw.value(rg, p, "latency_periods")).astype(jnp.int32)
    lo, hi = dr.latency_substeps if dr.enabled else (0, 0)
    if dr.box_full_prob >= 1.0:
        return jax.random.randint(key, (), lo, hi + 1)
    return jnp.floor(box_uniform(dr, key, (lo, hi + 1.0), float(lo))).astype(jnp.int32)


def encoder_offsets(
    dr: DomainRandomization, key: jax.Array, nu: int, scenario: jax.Array | None = None
) -> jax.Array:
    """Per-episode encoder offsets (rad), each joint its own sign: uniform within
    +-`encoder_offset_rad` (inner box: toward 0), or as far as the scenario's position on the
    box's `encoder_offset_rad` axis."""
    lim = dr.encoder_offset_rad
    if not dr.enabled or lim <= 0.0:
        return jnp.zeros(nu)
    if _mixture(dr, scenario):
        assert scenario is not None
        k_sign, k_jit = jax.random.split(key)
        reach = jnp.abs(scenario[box_draw.IDX["encoder_offset_rad"]])
        sign = jnp.where(jax.random.uniform(k_sign, (nu,)) < 0.5, -1.0, 1.0)
        j = box_draw.JOINT_JITTER
        p = jnp.clip(reach + jax.random.uniform(k_jit, (nu,), minval=-j, maxval=j), 0.0, 1.0)
        return sign * p * lim
    return box_uniform(dr, key, (-lim, lim), 0.0, (nu,))


def _next_command_tick(
    cfg: EnvConfig, rc: RobotConsts, tick: jax.Array, rng: jax.Array
) -> jax.Array:
    if cfg.cmd_change_s is None:
        return tick + int(round(cfg.cmd_resample_s / rc.dt))
    lo, hi = cfg.cmd_change_s
    gap = jax.random.uniform(rng, minval=lo / rc.dt, maxval=hi / rc.dt)
    return tick + jnp.maximum(gap.astype(jnp.int32), 1)


def reset_mdp(
    cfg: EnvConfig,
    rc: RobotConsts,
    rs: RobotState,
    rng: jax.Array,
    scenario: jax.Array | None = None,
) -> MdpState:
    """A new episode's MDP memory. `scenario`: the positions of the env's physics variant in
    the box (`box_draw`), for the per-episode axes when the draw is a mixture."""
    k_cmd, k_push, k_next = jax.random.split(rng, 3)
    k_imu, k_noise, k_change = jax.random.split(jax.random.fold_in(rng, 7), 3)
    # its own fold, so every other draw stays as it was before offsets existed
    k_offset = jax.random.fold_in(rng, 11)
    noise_lo, noise_hi = cfg.dr.noise_scale
    noise = box_uniform(cfg.dr, k_noise, (noise_lo, noise_hi), 1.0)
    if _mixture(cfg.dr, scenario):
        assert scenario is not None
        p = _scenario_jitter(k_noise, scenario)[box_draw.IDX["noise_scale"]]
        noise = box_draw.value(box_draw.training_ranges(cfg.dr, 1.0), p, "noise_scale")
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
        imu_quat=imu_mount(cfg, k_imu, scenario),
        noise_scale=noise,
        next_cmd_tick=_next_command_tick(cfg, rc, jnp.zeros((), jnp.int32), k_change),
        q_offset=encoder_offsets(cfg.dr, k_offset, rc.default_q.shape[0], scenario),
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
        q_offset=ms.q_offset,
    )
    obs = observation(cfg, rc, rs, new_ms, k_noise)
    truncated = tick >= int(round(cfg.episode_s / rc.dt))
    return StepOut(new_ms, obs, reward, terms, done, truncated & ~done, push)
