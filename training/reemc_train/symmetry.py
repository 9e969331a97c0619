"""The robot's left-right mirror, and the symmetry loss that asks the policy to respect it.

REEM-C is symmetric about its sagittal (x-z) plane, so a walking policy should be too: the
mirror of what it does in a state is what it should do in the mirrored state. PPO does not
enforce this, and a policy trained long enough drifts into one-sided habits: v2 at 501.4M tracks
(0, 0.3, 0.5) to 0.08 rad/s and its mirror (0, -0.3, -0.5) to 0.16. The loss of Mittal et al.
2024 ("Symmetry considerations for learning task symmetric robot policies") charges the squared
gap between the policy's mean at a mirrored observation and the mirror of its mean.

Everything here is derived from the MJCF and the observation layout (`mdp_types.OBS_SEGMENTS`):
joints pair by name (leg_left_k <-> leg_right_k), and each pair's sign is whether the left
joint's axis, reflected, is the right joint's axis. A rotation axis is a pseudovector, so the
reflection y -> -y maps it to (-x, y, -z): yaw and roll joints change sign, pitch joints keep it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reemc_train.mdp_types import OBS_SEGMENTS, OBS_SIZE, OBS_SLICES
from reemc_train.robot import Robot

# y -> -y on a polar vector (position, velocity, gravity) and on a pseudovector (angular velocity,
# rotation axis)
POLAR = np.array([1.0, -1.0, 1.0])
PSEUDO = np.array([-1.0, 1.0, -1.0])


class MirrorError(ValueError):
    """The model is not left-right symmetric where the mirror needs it to be."""


@dataclass(frozen=True)
class SignedPermutation:
    """x -> sign * x[index]: a mirror as a permutation with signs (its own inverse)."""

    index: np.ndarray  # (n,) int
    sign: np.ndarray  # (n,) +-1

    def __call__(self, x: Any) -> Any:
        """Mirror the last axis of `x` (numpy or jax)."""
        return x[..., self.index] * self.sign

    def matrix(self) -> np.ndarray:
        m = np.zeros((len(self.index), len(self.index)))
        m[np.arange(len(self.index)), self.index] = self.sign
        return m


def _partner(name: str) -> str:
    if "_left_" in name:
        return name.replace("_left_", "_right_")
    if "_right_" in name:
        return name.replace("_right_", "_left_")
    return name


def joint_mirror(robot: Robot) -> SignedPermutation:
    """The mirror of a joint vector in policy order (positions, velocities, targets, actions),
    from the joints' names and world axes at the "stand" keyframe."""
    m = robot.model
    d = mujoco.MjData(m)
    d.qpos[:] = robot.init_qpos
    mujoco.mj_kinematics(m, d)
    names = list(robot.joint_names)
    axis = {}
    for n in names:
        axis[n] = d.xaxis[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)].copy()
    index, sign = [], []
    for n in names:
        p = _partner(n)
        if p not in names:
            raise MirrorError(f"joint {n}: its mirror {p} is not a policy joint")
        s = float(np.dot(PSEUDO * axis[p], axis[n]))
        if abs(abs(s) - 1.0) > 1e-6:
            raise MirrorError(f"joints {n} and {p}: axes {axis[n]} and {axis[p]} are not mirrors")
        index.append(names.index(p))
        sign.append(np.sign(s))
    mirror = SignedPermutation(np.array(index), np.array(sign))
    lo, hi = mirror(robot.lower), mirror(robot.upper)
    # a joint whose sign flips swaps its ends: the mirrored range is [-hi', -lo']
    mlo, mhi = np.minimum(lo, hi), np.maximum(lo, hi)
    for what, a, b in (("lower limits", mlo, robot.lower), ("upper limits", mhi, robot.upper)):
        if not np.allclose(a, b, atol=1e-5):
            raise MirrorError(f"the joints' {what} are not mirror images: {a} vs {b}")
    if not np.allclose(mirror(robot.default_q), robot.default_q, atol=1e-6):
        raise MirrorError(f"the stand pose is not symmetric: {robot.default_q}")
    return mirror


def observation_mirror(joints: SignedPermutation) -> SignedPermutation:
    """The mirror of the policy's 45 numbers, segment by segment (`OBS_SEGMENTS`).

    The clock's mirror is half a cycle on: the left leg's swing becomes the right's
    (`gait_clock.desired_stance`), and (sin, cos) of phase + 1/2 is (-sin, -cos)."""
    per_segment = {
        "yaw_rate": (np.array([0]), np.array([-1.0])),  # z of a pseudovector
        "projected_gravity": (np.arange(3), POLAR),
        "command": (np.arange(3), np.array([1.0, -1.0, -1.0])),  # vx, vy, yaw rate
        "joint_pos": (joints.index, joints.sign),
        "joint_vel": (joints.index, joints.sign),
        "last_action": (joints.index, joints.sign),
        "clock": (np.arange(2), np.array([-1.0, -1.0])),
    }
    if set(per_segment) != {n for n, _ in OBS_SEGMENTS}:
        raise MirrorError(f"no mirror for observation segments {[n for n, _ in OBS_SEGMENTS]}")
    index = np.zeros(OBS_SIZE, int)
    sign = np.zeros(OBS_SIZE)
    for name, (i, s) in per_segment.items():
        sl = OBS_SLICES[name]
        if len(i) != sl.stop - sl.start:
            raise MirrorError(f"segment {name}: {sl.stop - sl.start} numbers, a mirror of {len(i)}")
        index[sl] = sl.start + i
        sign[sl] = s
    return SignedPermutation(index, sign)


@dataclass(frozen=True)
class Mirror:
    """The policy's mirror: of its observation and of its action."""

    obs: SignedPermutation
    action: SignedPermutation

    @staticmethod
    def of(robot: Robot) -> Mirror:
        joints = joint_mirror(robot)
        return Mirror(obs=observation_mirror(joints), action=joints)


def add_symmetry_loss(
    total: jax.Array,
    metrics: dict[str, Any],
    policy_apply: Any,
    normalizer: Any,
    params: Any,
    obs: Any,
    mirror: Mirror,
    coef: float,
    actor_key: str | None = None,
) -> tuple[jax.Array, dict[str, Any]]:
    """PPO's loss and metrics with `coef` x `symmetry_loss` added (measured and logged at weight 0
    too; not charged then): the one place either trainer adds the term. `params` is Brax's
    `PPONetworkParams` (its `.policy`)."""
    sym = symmetry_loss(policy_apply, normalizer, params.policy, obs, mirror, actor_key)
    if coef:  # a static choice: without it the gradients are PPO's own
        total = total + coef * sym
    return total, {**metrics, "total_loss": total, "symmetry_loss": sym}


def symmetry_loss(
    policy_apply: Any,
    normalizer: Any,
    policy_params: Any,
    obs: Any,
    mirror: Mirror,
    actor_key: str | None = None,
) -> jax.Array:
    """Mean over the batch and the joints of (loc(M o) - M loc(o))^2, loc the policy's mean
    before tanh (an odd function, so the squashed action mirrors the same way). The mirrored
    side carries the gradient; the target M loc(o) is held fixed, as in Mittal et al.

    `policy_apply(normalizer, params, obs)` is Brax's policy network; with the privileged
    critic `obs` is a dict and only `actor_key` is mirrored (the actor reads nothing else)."""
    nu = len(mirror.action.index)
    idx, sgn = jnp.asarray(mirror.obs.index), jnp.asarray(mirror.obs.sign, jnp.float32)
    if actor_key is None:
        mirrored = obs[..., idx] * sgn
    else:
        mirrored = {**obs, actor_key: obs[actor_key][..., idx] * sgn}
    loc = policy_apply(normalizer, policy_params, obs)[..., :nu]
    loc_m = policy_apply(normalizer, policy_params, mirrored)[..., :nu]
    aidx, asgn = jnp.asarray(mirror.action.index), jnp.asarray(mirror.action.sign, jnp.float32)
    target = jax.lax.stop_gradient(loc[..., aidx] * asgn)
    return jnp.mean(jnp.square(loc_m - target))
