"""From physics to the MDP: the RobotState both backends build from a state vector + sensors.

Both backends hold MuJoCo's FULLPHYSICS state layout (time, qpos, qvel) and the model's
sensordata (MJX computes the same sensors), so one extraction serves both.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reemc_train import mdp
from reemc_train.robot import Robot

STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def robot_consts(robot: Robot, cfg: mdp.EnvConfig) -> mdp.RobotConsts:
    return mdp.RobotConsts(
        default_q=jnp.asarray(robot.default_q, jnp.float32),
        lower=jnp.asarray(robot.lower, jnp.float32),
        upper=jnp.asarray(robot.upper, jnp.float32),
        action_scale=jnp.asarray(cfg.action_scale, jnp.float32),
        mass=robot.mass,
        dt=robot.control_period_s,
        sole_length=robot.sole_length,
    )


class StateLayout:
    """Where each quantity sits in a FULLPHYSICS state vector and in sensordata."""

    def __init__(self, robot: Robot) -> None:
        m = robot.model
        self.nstate = mujoco.mj_stateSize(m, STATE_SPEC)
        assert self.nstate == 1 + m.nq + m.nv + m.na, "unexpected state layout"
        self.qpos0 = 1
        self.qvel0 = 1 + m.nq
        self.q = self.qpos0 + robot.qpos_adr
        self.qd = self.qvel0 + robot.qvel_adr
        s = robot.sensor
        self.sens = {k: (v.start, v.stop) for k, v in s.items()}
        self.tau = np.array([s[f"{n}_torque"].start for n in robot.joint_names])
        # the MJCF's left-right contact sensors (none in reemc_feet_only.xml)
        self.self_contact = np.array(
            [v.start for k, v in sorted(s.items()) if k.startswith("self_")], dtype=np.int64
        )


def robot_state_from_arrays(lay: StateLayout, state: jax.Array, sens: jax.Array) -> mdp.RobotState:
    """One env: FULLPHYSICS state + sensordata -> RobotState."""

    def sd(name: str) -> jax.Array:
        a, b = lay.sens[name]
        return sens[a:b]

    return mdp.RobotState(
        base_pos=state[lay.qpos0 : lay.qpos0 + 3],
        base_quat=state[lay.qpos0 + 3 : lay.qpos0 + 7],
        base_linvel=state[lay.qvel0 : lay.qvel0 + 3],
        gyro=sd("imu_gyro"),
        q=state[lay.q],
        qd=state[lay.qd],
        tau=sens[lay.tau],
        # MuJoCo's force sensor reports what the sole exerts on its parent: -z when loaded
        foot_force=jnp.maximum(
            -jnp.stack([sd("left_foot_force")[2], sd("right_foot_force")[2]]), 0.0
        ),
        foot_linvel=jnp.stack([sd("left_foot_linvel"), sd("right_foot_linvel")]),
        foot_pos=jnp.stack([sd("left_foot_pos"), sd("right_foot_pos")]),
        head_pos=sd("head_pos"),
        self_contact=jnp.sum(jnp.minimum(sens[lay.self_contact], 1.0)),
    )


def robot_state_at_rest(lay: StateLayout, robot: Robot, state: jax.Array) -> mdp.RobotState:
    """A freshly reset env (at rest on both feet): what the observation and MDP memory need,
    without running the physics forward."""
    z3 = jnp.zeros(3)
    nu = robot.nu
    return mdp.RobotState(
        base_pos=state[lay.qpos0 : lay.qpos0 + 3],
        base_quat=state[lay.qpos0 + 3 : lay.qpos0 + 7],
        base_linvel=z3,
        gyro=z3,
        q=state[lay.q],
        qd=jnp.zeros(nu),
        tau=jnp.zeros(nu),
        foot_force=jnp.full((2,), robot.mass * 9.81 / 2),
        foot_linvel=jnp.zeros((2, 3)),
        foot_pos=jnp.zeros((2, 3)) + jnp.array([[0.0, 0.1, 0.0], [0.0, -0.1, 0.0]]),
        head_pos=state[lay.qpos0 : lay.qpos0 + 3],
        self_contact=jnp.zeros(()),
    )
