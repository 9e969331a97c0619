"""Native-MuJoCo physics backend for CPU training: batched `mujoco.rollout` + the shared MDP.

The physics runs in MuJoCo's C engine on all cores (`mujoco.rollout.Rollout`); the MDP
(observation, rewards, termination, commands) is the same JAX code the MJX backend runs, jitted
and vmapped over the batch. Domain randomisation of physics parameters uses a pool of model
variants (envs share them round-robin); it is redrawn by `redraw_variants`.
"""

from __future__ import annotations

import copy
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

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


def robot_state_from_arrays(
    lay: StateLayout, state: jax.Array, sens: jax.Array
) -> mdp.RobotState:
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
        foot_force=jnp.maximum(-jnp.stack([sd("left_foot_force")[2], sd("right_foot_force")[2]]), 0.0),
        foot_linvel=jnp.stack([sd("left_foot_linvel"), sd("right_foot_linvel")]),
        foot_pos=jnp.stack([sd("left_foot_pos"), sd("right_foot_pos")]),
        head_pos=sd("head_pos"),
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
    )


def randomize_model(robot: Robot, cfg: mdp.EnvConfig, rng: np.random.Generator) -> mujoco.MjModel:
    """A physics variant: friction, link masses, payload, servo gains (DomainRandomization)."""
    m = copy.deepcopy(robot.model)
    dr = cfg.dr
    if not dr.enabled:
        return m
    m.pair_friction[:, :2] = rng.uniform(*dr.friction)
    scale = rng.uniform(*dr.mass_scale, size=m.nbody)
    scale[0] = 1.0
    m.body_mass[:] = robot.model.body_mass * scale
    m.body_inertia[:] = robot.model.body_inertia * scale[:, None]
    m.body_mass[1] += rng.uniform(*dr.base_mass_add_kg)
    kp = robot.kp * rng.uniform(*dr.kp_scale, size=robot.nu)
    kd = robot.kd * rng.uniform(*dr.kd_scale, size=robot.nu)
    m.actuator_gainprm[:, 0] = kp
    m.actuator_biasprm[:, 1] = -kp
    m.actuator_biasprm[:, 2] = -kd
    return m


class NativeEnv:
    """A batch of REEM-C environments with automatic reset, stepped by MuJoCo's C engine."""

    def __init__(
        self,
        robot: Robot,
        cfg: mdp.EnvConfig,
        num_envs: int,
        seed: int = 0,
        nthread: int = 2,
        n_variants: int = 32,
    ) -> None:
        self.robot, self.cfg, self.n = robot, cfg, num_envs
        self.rc = robot_consts(robot, cfg)
        self.lay = StateLayout(robot)
        self.np_rng = np.random.default_rng(seed)
        self.n_variants = n_variants if cfg.dr.enabled else 1
        self.redraw_variants()
        self.datas = [mujoco.MjData(robot.model) for _ in range(max(nthread, 1))]
        self.roller = rollout.Rollout(nthread=nthread)
        self.sub = robot.control_substeps
        self.control = np.zeros((num_envs, self.sub, robot.nu))
        self._st = np.zeros((num_envs, self.sub, self.lay.nstate))
        self._sd = np.zeros((num_envs, self.sub, robot.model.nsensordata))
        self.prev_target = np.tile(robot.default_q, (num_envs, 1))
        self.latency = np.zeros(num_envs, dtype=np.int64)
        self._build_fns()
        self.key = jax.random.PRNGKey(seed)
        self.state = np.zeros((num_envs, self.lay.nstate))
        self.ms: mdp.MdpState | None = None
        self.obs: jax.Array | None = None

    # ------------------------------------------------------------------------------------------
    def redraw_variants(self) -> None:
        self.variants = [
            randomize_model(self.robot, self.cfg, self.np_rng) for _ in range(self.n_variants)
        ]
        self.models = [self.variants[i % self.n_variants] for i in range(self.n)]

    def _build_fns(self) -> None:
        cfg, rc, lay, robot = self.cfg, self.rc, self.lay, self.robot

        def reset_one(state: jax.Array, rng: jax.Array) -> tuple[mdp.MdpState, jax.Array]:
            rs = robot_state_at_rest(lay, robot, state)
            k1, k2 = jax.random.split(rng)
            ms = mdp.reset_mdp(cfg, rc, rs, k1)
            return ms, mdp.observation(cfg, rc, rs, ms, k2)

        def step_one(state: jax.Array, sens: jax.Array, ms: mdp.MdpState, action: jax.Array):
            rs = robot_state_from_arrays(lay, state, sens)
            return mdp.step_mdp(cfg, rc, rs, ms, action)

        self._reset = jax.jit(jax.vmap(reset_one))
        self._step = jax.jit(jax.vmap(step_one))
        self._target = jax.jit(jax.vmap(lambda a: mdp.action_to_target(rc, a)))

    def initial_states(self, n: int) -> np.ndarray:
        r, m = self.robot, self.robot.model
        s = np.zeros((n, self.lay.nstate))
        qpos = np.tile(r.init_qpos, (n, 1))
        qpos[:, r.qpos_adr] += self.np_rng.uniform(
            -self.cfg.init_joint_noise, self.cfg.init_joint_noise, (n, r.nu)
        )
        qpos[:, r.qpos_adr] = np.clip(qpos[:, r.qpos_adr], r.lower, r.upper)
        psi = self.np_rng.uniform(-np.pi, np.pi, n)
        qpos[:, 3:7] = np.stack([np.cos(psi / 2), 0 * psi, 0 * psi, np.sin(psi / 2)], 1)
        s[:, self.lay.qpos0 : self.lay.qpos0 + m.nq] = qpos
        return s

    def _fresh(self, ended: np.ndarray) -> tuple[Any, jax.Array]:
        """Reset the rows where `ended`; the reset is computed for every row and selected, so
        the jitted function keeps one shape (no recompilation per number of resets)."""
        n = self.n
        fresh = self.initial_states(n)
        self.state[ended] = fresh[ended]
        self.prev_target[ended] = self.robot.default_q
        lo, hi = self.cfg.dr.latency_substeps if self.cfg.dr.enabled else (0, 0)
        self.latency[ended] = self.np_rng.integers(lo, hi + 1, n)[ended]
        self.key, k = jax.random.split(self.key)
        return self._reset(jnp.asarray(self.state), jax.random.split(k, n))

    def reset(self) -> jax.Array:
        self.ms, self.obs = self._fresh(np.ones(self.n, dtype=bool))
        return self.obs

    def step(self, action: jax.Array) -> tuple[jax.Array, mdp.StepOut]:
        """Advance every env one control period. Returns the next observation (after automatic
        reset where an episode ended) and the step's outputs (terminal values)."""
        assert self.ms is not None
        target = np.asarray(self._target(action), dtype=np.float64)
        sub = np.arange(self.sub)[None, :, None]
        self.control[:] = np.where(
            sub < self.latency[:, None, None], self.prev_target[:, None, :], target[:, None, :]
        )
        self.prev_target = target
        st, sd = self._st, self._sd
        self.roller.rollout(
            self.models, self.datas, self.state, self.control, nstep=self.sub,
            state=st, sensordata=sd, skip_checks=True,
        )
        self.state = st[:, -1].copy()
        self.state[:, 0] = 0.0  # time is not part of the MDP; keep it from growing
        out = self._step(jnp.asarray(self.state), jnp.asarray(sd[:, -1]), self.ms, action)
        push = np.asarray(out.push)
        if np.any(push):
            self.state[:, self.lay.qvel0 : self.lay.qvel0 + 2] += push
        ended = np.asarray(out.done | out.truncated)
        ms, obs = out.ms, out.obs
        if np.any(ended):
            rms, robs = self._fresh(ended)
            m = jnp.asarray(ended)
            ms = jax.tree.map(lambda a, b: jnp.where(m.reshape((-1,) + (1,) * (a.ndim - 1)), b, a), ms, rms)
            obs = jnp.where(m[:, None], robs, obs)
        self.ms, self.obs = ms, obs
        return obs, out
