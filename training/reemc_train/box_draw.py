"""How training draws the robustness box when the draw is shaped like the box (`box_draw`).

The box (sim_bridge/box.py) asks for every axis at its extremes with the others at nominal, for
corners with every axis at half its extreme, and for the nominal robot. Drawing each axis
independently (`box_full_prob`) puts most episodes in combinations nothing asks for. A
*scenario* couples the axes instead: one signed position per axis, -1 the training range's low
end, 0 nominal, +1 its high end, drawn as a mixture of

- nominal: every axis within `NOMINAL_REACH` of nominal;
- one axis far: one axis `FAR_REACH` of the way to an end, the rest nominal;
- half corner: every axis `HALF_REACH` of the way to an end, signs at random;
- inner: every axis uniform within half of the way to either end.

One scenario is drawn per physics variant; the per-episode axes (latency, IMU mount, noise) of
the envs on that variant read the same scenario, so "one axis far" means one. Pure JAX.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from sim_bridge import box

from reemc_train.env_config import DomainRandomization

AXES: tuple[str, ...] = tuple(a.name for a in box.AXES)
IDX: dict[str, int] = {n: i for i, n in enumerate(AXES)}
KINDS = ("nominal", "axis", "corner", "inner")
NOMINAL_REACH = 0.15
FAR_REACH = (0.6, 1.0)
HALF_REACH = (0.35, 0.65)
JOINT_JITTER = 0.1  # per joint, around the axis's position (kp, kd, effort limits)


def training_ranges(dr: DomainRandomization, model_mass: float) -> jax.Array:
    """(n_axes, 3): lo, hi, nominal of each box axis as training draws it (with its margins).
    Latency in substeps, continuous (floored where drawn); the IMU mount in degrees."""
    mass = dr.whole_mass_kg if dr.whole_mass_kg is not None else (model_mass, model_mass)
    blend = dr.effort_blend if dr.effort_blend is not None else (1.0, 1.0)
    lat_lo, lat_hi = dr.latency_substeps
    t = dr.imu_tilt_deg
    rows = {
        "mass_kg": (mass[0], mass[1], model_mass),
        "latency_periods": (float(lat_lo), lat_hi + 1.0 - 1e-6, float(lat_lo)),
        "kp_scale": (*dr.kp_scale, 1.0),
        "kd_scale": (*dr.kd_scale, 1.0),
        "effort_blend": (*blend, 1.0),
        "friction": (*dr.friction, 1.0),
        "imu_roll_deg": (-t, t, 0.0),
        "imu_pitch_deg": (-t, t, 0.0),
        "noise_scale": (*dr.noise_scale, 1.0),
        "encoder_offset_rad": (-dr.encoder_offset_rad, dr.encoder_offset_rad, 0.0),
    }
    return jnp.array([rows[n] for n in AXES], jnp.float32)


def scenario(dr: DomainRandomization, ranges: jax.Array, key: jax.Array) -> jax.Array:
    """One scenario: (n_axes,) signed positions in [-1, 1]."""
    n = len(AXES)
    k_kind, k_axis, k_sign, k_far, k_half, k_nom, k_inner = jax.random.split(key, 7)
    probs = jnp.asarray(dr.box_mixture, jnp.float32)
    kind = jax.random.choice(k_kind, len(KINDS), p=probs / jnp.sum(probs))
    lo, hi, nom = ranges[:, 0], ranges[:, 1], ranges[:, 2]
    sign = jnp.where(jax.random.uniform(k_sign, (n,)) < 0.5, -1.0, 1.0)
    # an axis whose nominal is at an end (latency 0, the MJCF's effort limits) goes the other way
    sign = jnp.where(nom - lo <= 0, 1.0, jnp.where(hi - nom <= 0, -1.0, sign))
    nominal = jax.random.uniform(k_nom, (n,), minval=-NOMINAL_REACH, maxval=NOMINAL_REACH)
    axis = jax.random.randint(k_axis, (), 0, n)
    far = sign[axis] * jax.random.uniform(k_far, (), minval=FAR_REACH[0], maxval=FAR_REACH[1])
    one_axis = nominal.at[axis].set(far)
    corner = sign * jax.random.uniform(k_half, (n,), minval=HALF_REACH[0], maxval=HALF_REACH[1])
    inner = jax.random.uniform(k_inner, (n,), minval=-0.5, maxval=0.5)
    return jnp.select([kind == 0, kind == 1, kind == 2], [nominal, one_axis, corner], inner)


def value(ranges: jax.Array, p: jax.Array, axis: str) -> jax.Array:
    """The value at signed position `p` (any shape) along `axis`."""
    lo, hi, nom = ranges[IDX[axis]]
    return jnp.where(p >= 0, nom + p * (hi - nom), nom + (-p) * (lo - nom))


def per_joint(ranges: jax.Array, p: jax.Array, axis: str, key: jax.Array, nu: int) -> Any:
    """`nu` values around the axis's position (each joint's servo differs a little)."""
    pj = p[IDX[axis]] + jax.random.uniform(key, (nu,), minval=-JOINT_JITTER, maxval=JOINT_JITTER)
    return value(ranges, jnp.clip(pj, -1.0, 1.0), axis)
