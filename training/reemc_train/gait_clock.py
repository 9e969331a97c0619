"""The gait clock (Singh et al. 2022): phase, its observation, segments and the stance schedule
the rewards ask for."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reemc_train.env_config import EnvConfig, GaitClock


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
