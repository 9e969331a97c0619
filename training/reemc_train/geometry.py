"""Quaternion and frame helpers (w x y z quaternions, jax)."""

from __future__ import annotations

import jax
import jax.numpy as jnp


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
