"""Native-MuJoCo physics backend for CPU training: batched `mujoco.rollout` + the shared MDP.

The physics runs in MuJoCo's C engine on all cores (`mujoco.rollout.Rollout`); the MDP
(observation, rewards, termination, commands) is the same JAX code the MJX backend runs, jitted
and vmapped over the batch. Domain randomisation of physics parameters uses a pool of model
variants (envs share them round-robin); it is redrawn by `redraw_variants`.
"""

from __future__ import annotations

import copy
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import rollout

from reemc_train import actuation, box_draw, mdp, privileged
from reemc_train.curriculum import Curriculum
from reemc_train.robot import Robot
from reemc_train.robot_state import (
    StateLayout,
    robot_consts,
    robot_state_at_rest,
    robot_state_from_arrays,
)


class DrawnVariant(NamedTuple):
    """A model variant and the box scenario its physics followed (`box_draw`; zeros, the
    nominal, when the draw follows none). The env's episodes on the variant, and the evaluator's
    DR-on draw, take their latency, IMU mount and noise at that scenario."""

    model: mujoco.MjModel
    scenario: np.ndarray


def draw_variant(
    robot: Robot, cfg: mdp.EnvConfig, key: jax.Array, scenario: np.ndarray | None = None
) -> DrawnVariant:
    """One draw of `mdp.sample_physics` applied to a copy of the model, at `scenario`'s positions
    in the box when one is given (the curriculum's); a mixture draws its scenario here, once."""
    m = copy.deepcopy(robot.model)
    if not cfg.dr.enabled:
        return DrawnVariant(m, np.zeros(len(box_draw.AXES), np.float32))
    if scenario is None and cfg.dr.follows_scenarios():
        scenario = np.asarray(mdp.physics_scenario(cfg, key, robot.mass), np.float32)
    if scenario is not None:
        draw = mdp.sample_physics_scenario(
            cfg, m.nbody, robot.nu, key, robot.mass, jnp.asarray(scenario)
        )
    else:
        draw = mdp.sample_physics(cfg, m.nbody, robot.nu, key, model_mass=robot.mass)
    ps = jax.tree.map(np.asarray, draw)
    m.pair_friction[:, :2] = ps.friction
    m.body_mass[:] = robot.model.body_mass * ps.mass_scale
    m.body_inertia[:] = robot.model.body_inertia * ps.mass_scale[:, None]
    m.body_mass[1] += ps.base_mass_add
    kp, kd = robot.kp * ps.kp_scale, robot.kd * ps.kd_scale
    m.actuator_gainprm[:, 0] = kp
    m.actuator_biasprm[:, 1] = -kp
    m.actuator_biasprm[:, 2] = -kd
    limit = robot.effort_limits(ps.effort_blend)
    m.actuator_forcerange[:] = np.stack([-limit, limit], axis=1)
    dof = robot.qvel_adr
    m.dof_damping[dof] = robot.model.dof_damping[dof] * ps.damping_scale
    m.dof_armature[dof] = robot.model.dof_armature[dof] * ps.armature_scale
    m.dof_frictionloss[dof] = robot.model.dof_frictionloss[dof] + ps.frictionloss
    nominal = np.zeros(len(box_draw.AXES), np.float32)
    return DrawnVariant(m, nominal if scenario is None else np.asarray(scenario, np.float32))


def randomize_model(
    robot: Robot, cfg: mdp.EnvConfig, key: jax.Array, scenario: np.ndarray | None = None
) -> mujoco.MjModel:
    """`draw_variant`'s model alone."""
    return draw_variant(robot, cfg, key, scenario).model


# an episode still up at a redraw counts for the curriculum once it ran this long (5 s)
ADR_MIN_TICKS = 250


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
        critic_obs: bool = False,
    ) -> None:
        """`critic_obs`: observations are Brax's dict, the actor's 45 numbers under
        `privileged.ACTOR_KEY` and the critic's privileged vector under `CRITIC_KEY`."""
        self.robot, self.cfg, self.n = robot, cfg, num_envs
        self.critic_obs = critic_obs
        self._nominal = privileged.model_fields(robot.model)
        # the curriculum (box_draw "adr"): which boundary each variant probes, and which
        # episodes ran wholly under the current variants (`epoch`)
        self.adr = Curriculum() if cfg.dr.enabled and cfg.dr.box_draw == "adr" else None
        self._ranges = np.asarray(box_draw.training_ranges(cfg.dr, robot.mass))
        self.epoch = 0
        self.ep_epoch = np.zeros(num_envs, np.int64)
        self.ep_ticks = np.zeros(num_envs, np.int64)
        self.probe = np.full(num_envs, -1, np.int64)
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
        lat_hi = cfg.dr.latency_substeps[1] if cfg.dr.enabled else 0
        self.depth = actuation.history_depth(lat_hi, self.sub)
        # targets of this and earlier periods, newest first (the latency queue)
        self.history = np.tile(robot.default_q, (num_envs, self.depth, 1))
        self.latency = np.zeros(num_envs, dtype=np.int64)
        self._build_fns()
        self.key = jax.random.PRNGKey(seed)
        self.state = np.zeros((num_envs, self.lay.nstate))
        self.ms: mdp.MdpState | None = None
        self.obs: jax.Array | None = None

    # ------------------------------------------------------------------------------------------
    def redraw_variants(self) -> None:
        keys = jax.random.split(
            jax.random.PRNGKey(int(self.np_rng.integers(2**31))), self.n_variants
        )
        per_env = np.arange(self.n) % self.n_variants
        if self.adr is not None:
            if self.epoch > 0:  # episodes still up after long enough under the variants: survived
                up = (self.ep_epoch == self.epoch) & (self.ep_ticks >= ADR_MIN_TICKS)
                self.adr.record(self.probe[up], np.zeros(int(up.sum()), bool))
                for line in self.adr.update():
                    print(f"curriculum: {line}", flush=True)
            scen, probe = self.adr.draw(self.n_variants, self.np_rng, self._ranges)
            self.variants = [
                randomize_model(self.robot, self.cfg, k, scen[i]) for i, k in enumerate(keys)
            ]
            self.probe = probe[per_env]
        else:
            drawn = [draw_variant(self.robot, self.cfg, k) for k in keys]
            self.variants = [d.model for d in drawn]
            scen = np.stack([d.scenario for d in drawn])
        self.epoch += 1
        self.models = [self.variants[i] for i in per_env]
        self.scenario = jnp.asarray(scen[per_env])
        feats = [
            privileged.physics_features(
                self._nominal, privileged.model_fields(v), self.robot.qvel_adr, np
            )
            for v in self.variants
        ]
        # (n, ...) per field: what each env's model runs, for the critic
        self.phys = privileged.PhysicsFeatures(
            *(
                jnp.asarray(np.stack(field)[per_env], jnp.float32)
                for field in zip(*feats, strict=True)
            )
        )

    def _build_fns(self) -> None:
        cfg, rc, lay, robot = self.cfg, self.rc, self.lay, self.robot

        sub_dt = robot.model.opt.timestep
        critic = self.critic_obs

        def with_critic(obs, rs, ms, phys, latency, push):
            if not critic:
                return obs
            priv = privileged.critic_observation(rc, rs, ms, obs, phys, latency * sub_dt, push)
            return {privileged.ACTOR_KEY: obs, privileged.CRITIC_KEY: priv}

        def reset_one(state: jax.Array, rng: jax.Array, phys, latency, scenario):
            rs = robot_state_at_rest(lay, robot, state)
            k1, k2 = jax.random.split(rng)
            # mdp uses the scenario only where the draw is a mixture or the curriculum's
            ms = mdp.reset_mdp(cfg, rc, rs, k1, scenario)
            obs = mdp.observation(cfg, rc, rs, ms, k2)
            return ms, with_critic(obs, rs, ms, phys, latency, jnp.zeros(2))

        def step_one(state, sens, ms: mdp.MdpState, action: jax.Array, phys, latency):
            rs = robot_state_from_arrays(lay, state, sens)
            out = mdp.step_mdp(cfg, rc, rs, ms, action)
            return out._replace(obs=with_critic(out.obs, rs, out.ms, phys, latency, out.push))

        self._reset = jax.jit(jax.vmap(reset_one))
        self._step = jax.jit(jax.vmap(step_one))
        self._target = jax.jit(jax.vmap(lambda a: mdp.action_to_target(rc, a)))
        self._latency = jax.jit(jax.vmap(lambda k, p: mdp.latency_draw(cfg.dr, k, p)))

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
        self.history[ended] = self.robot.default_q
        self.ep_epoch[ended] = self.epoch
        self.ep_ticks[ended] = 0
        self.latency[ended] = self._draw_latency(n)[ended]
        self.key, k = jax.random.split(self.key)
        return self._reset(
            jnp.asarray(self.state),
            jax.random.split(k, n),
            self.phys,
            jnp.asarray(self.latency),
            self.scenario,
        )

    def _draw_latency(self, n: int) -> np.ndarray:
        dr = self.cfg.dr
        if dr.uniform_latency():
            lo, hi = dr.latency_substeps if dr.enabled else (0, 0)
            return self.np_rng.integers(lo, hi + 1, n)
        keys = jax.random.split(jax.random.PRNGKey(int(self.np_rng.integers(2**31))), n)
        return np.asarray(self._latency(keys, self.scenario), np.int64)

    def reset(self) -> jax.Array:
        self.ms, self.obs = self._fresh(np.ones(self.n, dtype=bool))
        return self.obs

    def step(self, action: jax.Array) -> tuple[jax.Array, mdp.StepOut]:
        """Advance every env one control period. Returns the next observation (after automatic
        reset where an episode ended) and the step's outputs (terminal values)."""
        assert self.ms is not None
        target = np.asarray(self._target(action), dtype=np.float64)
        self.history = actuation.push_target(self.history, target, np)
        self.control[:] = actuation.substep_targets(self.history, self.latency, self.sub, np)
        st, sd = self._st, self._sd
        self.roller.rollout(
            self.models,
            self.datas,
            self.state,
            self.control,
            nstep=self.sub,
            state=st,
            sensordata=sd,
            skip_checks=True,
        )
        self.state = st[:, -1].copy()
        self.state[:, 0] = 0.0  # time is not part of the MDP; keep it from growing
        out = self._step(
            jnp.asarray(self.state),
            jnp.asarray(sd[:, -1]),
            self.ms,
            action,
            self.phys,
            jnp.asarray(self.latency),
        )
        push = np.asarray(out.push)
        if np.any(push):
            self.state[:, self.lay.qvel0 : self.lay.qvel0 + 2] += push
        ended = np.asarray(out.done | out.truncated)
        self.ep_ticks += 1
        if self.adr is not None and np.any(ended):
            whole = ended & (self.ep_epoch == self.epoch)
            self.adr.record(self.probe[whole], np.asarray(out.done)[whole])
        ms, obs = out.ms, out.obs
        if np.any(ended):
            rms, robs = self._fresh(ended)
            m = jnp.asarray(ended)
            ms = jax.tree.map(
                lambda a, b: jnp.where(m.reshape((-1,) + (1,) * (a.ndim - 1)), b, a), ms, rms
            )
            obs = jax.tree.map(lambda a, b: jnp.where(m[:, None], b, a), obs, robs)
        self.ms, self.obs = ms, obs
        return obs, out
