"""MJX physics backend: the shared MDP as a Brax environment, trained with Brax's own `ppo.train`.

This is the paper's route (Brax PPO on MJX, 8192 envs) for a GPU. The environment holds an
`mjx.Data`; after each control period it packs (time, qpos, qvel) and MJX's sensordata into the
same layout the native backend gets from `mujoco.rollout`, and calls the same MDP functions.
"""

from __future__ import annotations

import contextlib
import functools
import json
import pickle
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State
from brax.envs.wrappers.training import wrap as wrap_for_training
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks
from brax.training.agents.ppo import train as ppo
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from mujoco import mjx

from reemc_train import actuation, mdp, privileged, symmetry
from reemc_train.config import PPOConfig
from reemc_train.networks import critic_stats, make_networks, with_critic_key
from reemc_train.robot import Robot, load_robot
from reemc_train.robot_state import StateLayout, robot_consts, robot_state_from_arrays
from reemc_train.run_folder import (
    MetricsLog,
    TrainState,
    brax_params,
    hardware,
    load_checkpoint,
    plot_curves,
    read_changes,
    save_checkpoint,
)


def patch_jax_for_brax() -> None:
    """brax 0.14.2's ppo.train calls jax.device_put_replicated, removed in jax 0.10
    (google/brax#671). Reinstate it when missing (the GPU image may carry a newer jax)."""
    if hasattr(jax, "device_put_replicated"):
        return

    def device_put_replicated(x: Any, devices: list[Any]) -> Any:
        sh = NamedSharding(Mesh(np.array(devices), ("x",)), P("x"))
        return jax.tree.map(lambda y: jax.device_put(jnp.stack([y] * len(devices)), sh), x)

    jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]


@contextlib.contextmanager
def mirror_loss_in_brax(robot: Robot, coef: float, actor_key: str | None) -> Iterator[None]:
    """For the length of one `ppo.train`, Brax's PPO loss plus `coef` x the native route's mirror
    loss (`symmetry.symmetry_loss`, on the same batch, the same observation's mirror). Brax's
    trainer takes no extra loss term, but it builds its loss from `losses.compute_ppo_loss` when
    `train` is called, so that is the one name replaced here, and put back after."""
    if not coef:
        yield
        return
    mirror = symmetry.Mirror.of(robot)
    original = ppo_losses.compute_ppo_loss
    traced = [0]

    def with_mirror(
        params: Any, normalizer_params: Any, data: Any, rng: Any, ppo_network: Any, **kw: Any
    ) -> tuple[jax.Array, dict[str, Any]]:
        traced[0] += 1  # at trace time: the jitted update holds the term
        total, metrics = original(params, normalizer_params, data, rng, ppo_network, **kw)
        return symmetry.add_symmetry_loss(
            total,
            metrics,
            ppo_network.policy_network.apply,
            normalizer_params,
            params,
            data.observation,
            mirror,
            coef,
            actor_key,
        )

    ppo_losses.compute_ppo_loss = with_mirror
    print(f"the mirror loss (weight {coef:g}) is added to Brax's PPO loss", flush=True)
    try:
        yield
    finally:
        ppo_losses.compute_ppo_loss = original
    if not traced[0]:
        raise RuntimeError(
            "Brax's ppo.train did not build its loss from losses.compute_ppo_loss: the mirror"
            " loss was not charged (a Brax that changed how it builds the loss)"
        )


class ReemcMjxEnv(Env):
    def __init__(self, robot: Robot, cfg: mdp.EnvConfig, critic_obs: bool = False) -> None:
        """`critic_obs`: observations are Brax's dict, the actor's 45 numbers under
        `privileged.ACTOR_KEY` and the critic's privileged vector under `CRITIC_KEY` (the
        physics draws read back from the per-env model Brax's randomisation installs)."""
        self.robot, self.cfg, self.critic_obs = robot, cfg, critic_obs
        self._nominal = {k: np.asarray(v) for k, v in privileged.model_fields(robot.model).items()}
        self._dof = np.asarray(robot.qvel_adr)
        self.rc = robot_consts(robot, cfg)
        self.lay = StateLayout(robot)
        self.sys = mjx.put_model(robot.model)
        self._init_qpos = jnp.asarray(robot.init_qpos)
        self._default = jnp.asarray(robot.default_q)
        self._qadr = jnp.asarray(robot.qpos_adr)
        self._sub = robot.control_substeps
        lat_hi = cfg.dr.latency_substeps[1] if cfg.dr.enabled else 0
        self._depth = actuation.history_depth(lat_hi, self._sub)

    @property
    def observation_size(self) -> Any:
        if self.critic_obs:
            return {
                privileged.ACTOR_KEY: (mdp.OBS_SIZE,),
                privileged.CRITIC_KEY: (privileged.CRITIC_SIZE,),
            }
        return mdp.OBS_SIZE

    def _with_critic(
        self, obs: jax.Array, rs: mdp.RobotState, ms: mdp.MdpState, latency: jax.Array, push
    ) -> Any:
        if not self.critic_obs:
            return obs
        phys = privileged.physics_features(
            self._nominal, privileged.model_fields(self.sys), self._dof, jnp
        )
        lat_s = latency * self.robot.model.opt.timestep
        priv = privileged.critic_observation(self.rc, rs, ms, obs, phys, lat_s, push)
        return {privileged.ACTOR_KEY: obs, privileged.CRITIC_KEY: priv}

    @property
    def action_size(self) -> int:
        return self.robot.nu

    @property
    def backend(self) -> str:
        return "mjx"

    def _state_vec(self, d: mjx.Data) -> jax.Array:
        return jnp.concatenate([d.time[None] * 0.0, d.qpos, d.qvel])

    def reset(self, rng: jax.Array) -> State:
        k_q, k_yaw, k_lat, k_mdp, k_obs = jax.random.split(rng, 5)
        n = self.cfg.init_joint_noise
        q = self._default + jax.random.uniform(k_q, self._default.shape, minval=-n, maxval=n)
        q = jnp.clip(q, self.rc.lower, self.rc.upper)
        psi = jax.random.uniform(k_yaw, minval=-jnp.pi, maxval=jnp.pi)
        qpos = self._init_qpos.at[self._qadr].set(q)
        qpos = qpos.at[3:7].set(jnp.array([jnp.cos(psi / 2), 0.0, 0.0, jnp.sin(psi / 2)]))
        d = mjx.make_data(self.sys).replace(qpos=qpos, ctrl=self._default)
        d = mjx.forward(self.sys, d)
        rs = robot_state_from_arrays(self.lay, self._state_vec(d), d.sensordata)
        ms = mdp.reset_mdp(self.cfg, self.rc, rs, k_mdp)
        obs = mdp.observation(self.cfg, self.rc, rs, ms, k_obs)
        latency = mdp.latency_draw(self.cfg.dr, k_lat)
        obs = self._with_critic(obs, rs, ms, latency, jnp.zeros(2))
        info = {
            "ms": ms,
            "history": jnp.tile(self._default, (self._depth, 1)),
            "latency": latency,
        }
        metrics = {f"reward/{k}": jnp.zeros(()) for k in mdp.REWARD_NAMES}
        return State(d, obs, jnp.zeros(()), jnp.zeros(()), metrics, info)

    def step(self, state: State, action: jax.Array) -> State:
        target = mdp.action_to_target(self.rc, action)
        history = actuation.push_target(state.info["history"], target, jnp)
        ctrl = actuation.substep_targets(history, state.info["latency"], self._sub, jnp)

        def substep(j: int, d: mjx.Data) -> mjx.Data:
            return mjx.step(self.sys, d.replace(ctrl=ctrl[j]))

        d = jax.lax.fori_loop(0, self._sub, substep, state.pipeline_state)
        rs = robot_state_from_arrays(self.lay, self._state_vec(d), d.sensordata)
        out = mdp.step_mdp(self.cfg, self.rc, rs, state.info["ms"], action)
        d = d.replace(qvel=d.qvel.at[0:2].add(out.push))
        info = {**state.info, "ms": out.ms, "history": history}
        # keep what Brax's wrappers put in the metrics dict; the scan carry must keep its shape
        metrics = {**state.metrics, **{f"reward/{k}": v for k, v in out.terms.items()}}
        # time limits are Brax's EpisodeWrapper's job; `done` here means a real termination
        obs = self._with_critic(out.obs, rs, out.ms, state.info["latency"], out.push)
        return state.replace(
            pipeline_state=d,
            obs=obs,
            reward=out.reward,
            done=out.done.astype(jnp.float32),
            metrics=metrics,
            info=info,
        )


def randomization_fn(robot: Robot, cfg: mdp.EnvConfig, sys: mjx.Model, rng: jax.Array):
    """Brax's domain-randomisation hook: one `mdp.sample_physics` draw per environment."""
    nbody, nu = robot.model.nbody, robot.nu

    @jax.vmap
    def one(key: jax.Array):
        ps = mdp.sample_physics(cfg, nbody, nu, key, model_mass=robot.mass)
        kp = jnp.asarray(robot.kp) * ps.kp_scale
        kd = jnp.asarray(robot.kd) * ps.kd_scale
        mass = sys.body_mass * ps.mass_scale
        limit = robot.effort_limits(ps.effort_blend)
        return (
            sys.pair_friction.at[:, :2].set(ps.friction),
            mass.at[1].add(ps.base_mass_add),
            sys.body_inertia * ps.mass_scale[:, None],
            sys.actuator_gainprm.at[:, 0].set(kp),
            sys.actuator_biasprm.at[:, 1].set(-kp).at[:, 2].set(-kd),
            jnp.stack([-limit, limit], axis=1),
            sys.dof_damping.at[dof].multiply(ps.damping_scale),
            sys.dof_armature.at[dof].multiply(ps.armature_scale),
            sys.dof_frictionloss.at[dof].add(ps.frictionloss),
        )

    dof = jnp.asarray(robot.qvel_adr)
    fr, mass, inertia, gain, bias, force, damping, armature, frictionloss = one(rng)
    fields = {
        "pair_friction": fr,
        "body_mass": mass,
        "body_inertia": inertia,
        "actuator_gainprm": gain,
        "actuator_biasprm": bias,
        "actuator_forcerange": force,
    }
    dr = cfg.dr
    # the drive's draws only where configured: a v1/v2 configuration keeps its model as it was
    if dr.joint_damping_scale is not None:
        fields["dof_damping"] = damping
    if dr.armature_scale is not None:
        fields["dof_armature"] = armature
    if dr.frictionloss_nm is not None:
        fields["dof_frictionloss"] = frictionloss
    sys_v = sys.tree_replace(fields)
    in_axes = jax.tree.map(lambda _: None, sys)
    in_axes = in_axes.tree_replace({k: 0 for k in fields})
    return sys_v, in_axes


def train_mjx(
    run: Path,
    env_cfg: mdp.EnvConfig,
    ppo_cfg: PPOConfig,
    steps: int,
    seed: int,
    prof: dict[str, Any],
    deadline: float | None,
) -> None:
    """Brax PPO on MJX. Writes metrics.csv rows at each eval and a checkpoint.pkl holding the
    Brax params triple (the exporter reads either route's checkpoint)."""
    patch_jax_for_brax()
    robot = load_robot()
    critic = ppo_cfg.critic == "privileged"
    env = ReemcMjxEnv(robot, env_cfg, critic_obs=critic)
    net_factory = functools.partial(make_networks_factory, ppo_cfg=ppo_cfg)
    # Brax counts steps (and time) from 0 again when it restores params: a resumed run adds the
    # checkpoint's, so metrics, provenance and `--steps` (the total) go on where it stopped
    restore, done_steps, done_wall = None, 0, 0.0
    restore_value = True
    if (run / "checkpoint.pkl").exists():  # continue any route's checkpoint (CPU runs too)
        ts, _ = load_checkpoint(run / "checkpoint.pkl")
        restore, done_steps, done_wall = brax_params(ts), int(ts.env_steps), float(ts.wall_s)
        print(f"resuming from {run / 'checkpoint.pkl'} ({done_steps:,} steps before)")
        if critic and not isinstance(restore[0].mean, dict):
            # the actor of a symmetric run and a new critic (the value network's input differs)
            print("the privileged critic starts: a new value network, the actor kept")
            restore = (
                critic_normalizer(env, env_cfg, robot, restore, net_factory, seed),
                restore[1],
                restore[2],
            )
            restore_value = False
    if steps <= done_steps:
        print(f"already at {done_steps:,} steps, past --steps {steps:,} (a total): nothing to do")
        return
    log = MetricsLog(run / "metrics.csv")
    log.drop_after(done_steps)
    t0 = time.time()
    num_evals = int(prof.get("num_evals", 20))

    def wall() -> float:
        return done_wall + time.time() - t0

    def progress(step: int, metrics: dict[str, Any]) -> None:
        row = {"env_steps": done_steps + step, "wall_s": wall()}
        for k, v in metrics.items():
            row[k.replace("eval/episode_", "")] = float(np.asarray(v))
        log.write(row)
        print(
            json.dumps(
                {
                    "steps": row["env_steps"],
                    "wall_s": round(row["wall_s"]),
                    "return": row.get("reward", float("nan")),
                }
            ),
            flush=True,
        )

    def policy_params_fn(step: int, make_policy: Any, params: Any) -> None:
        _save(run, params, done_steps + step, wall(), ppo_cfg, robot)
        if deadline is not None and time.time() > deadline:
            raise TimeoutError("wall-clock budget reached")

    episode_length = int(
        prof.get("episode_length", round(env_cfg.episode_s / robot.control_period_s))
    )
    actor_key = privileged.ACTOR_KEY if critic else None
    try:
        with mirror_loss_in_brax(robot, ppo_cfg.symmetry_coef, actor_key):
            _, params, _ = ppo.train(
                environment=env,
                num_timesteps=steps - done_steps,
                num_evals=num_evals,
                episode_length=episode_length,
                num_eval_envs=int(prof.get("num_eval_envs", 128)),
                restore_params=restore,
                restore_value_fn=restore_value,
                num_envs=ppo_cfg.num_envs,
                batch_size=int(prof.get("batch_size", 256)),
                num_minibatches=ppo_cfg.num_minibatches,
                unroll_length=ppo_cfg.unroll_length,
                num_updates_per_batch=ppo_cfg.num_updates_per_batch,
                learning_rate=ppo_cfg.learning_rate,
                entropy_cost=ppo_cfg.entropy_cost,
                discounting=ppo_cfg.discounting,
                gae_lambda=ppo_cfg.gae_lambda,
                clipping_epsilon=ppo_cfg.clipping_epsilon,
                max_grad_norm=ppo_cfg.max_grad_norm,
                reward_scaling=ppo_cfg.reward_scaling,
                normalize_observations=True,
                network_factory=net_factory,
                randomization_fn=functools.partial(randomization_fn, robot, env_cfg)
                if env_cfg.dr.enabled
                else None,
                progress_fn=progress,
                policy_params_fn=policy_params_fn,
                seed=seed,
            )
        _save(run, params, steps, wall(), ppo_cfg, robot)
    except TimeoutError as e:
        print(f"stopped: {e}; the last checkpoint is kept")
    (run / "hardware.txt").write_text(hardware() + "\n" + str(jax.devices()) + "\n")
    # its rows are Brax evaluations (fresh episodes each), not iterations after a reset
    plot_curves(run / "metrics.csv", run / "curves.png", 0, read_changes(run))


def make_networks_factory(
    obs_size: Any, action_size: int, preprocess_observations_fn: Any, ppo_cfg: PPOConfig
):
    """Brax's `network_factory`: the networks of `networks.make_networks` (its normaliser is
    Brax's `running_statistics.normalize`, the one `normalize_observations=True` passes)."""
    del preprocess_observations_fn
    return make_networks(ppo_cfg, obs_size, action_size)


def critic_normalizer(
    env: ReemcMjxEnv,
    env_cfg: mdp.EnvConfig,
    robot: Robot,
    params: tuple[Any, Any, Any],
    net_factory: Any,
    seed: int,
    n_envs: int = 256,
    n_steps: int = 100,
) -> Any:
    """The normaliser of a symmetric run with the critic's key added, its statistics measured
    on a short rollout of the kept actor in the randomised envs (the count is shared with the
    actor's: a new key's statistics would never move from zero, `ppo_native.to_asymmetric`)."""
    norm, policy, _ = params
    k = jax.random.split(jax.random.PRNGKey(seed + 7), 3)
    rand = None
    if env_cfg.dr.enabled:
        rand = functools.partial(
            randomization_fn, robot, env_cfg, rng=jax.random.split(k[0], n_envs)
        )
    wrapped = wrap_for_training(
        env,
        episode_length=round(env_cfg.episode_s / robot.control_period_s),
        randomization_fn=rand,
    )
    c, p = privileged.CRITIC_KEY, privileged.CRITIC_SIZE
    dict_norm = with_critic_key(norm)
    net = net_factory(env.observation_size, env.action_size, None)
    act = ppo_networks.make_inference_fn(net)((dict_norm, policy))

    @jax.jit
    def rollout(key: jax.Array) -> jax.Array:
        state = wrapped.reset(jax.random.split(key, n_envs))

        def step(carry: Any, key: jax.Array):
            action, _ = act(carry.obs, key)
            nxt = wrapped.step(carry, action)
            return nxt, nxt.obs[c]

        _, seen = jax.lax.scan(step, state, jax.random.split(key, n_steps))
        return seen

    x = np.asarray(rollout(k[1]), np.float64).reshape(-1, p)
    return critic_stats(dict_norm, x.mean(axis=0), x.var(axis=0))


def _save(run: Path, params: Any, step: int, wall: float, ppo_cfg: PPOConfig, robot: Robot) -> None:
    """A checkpoint in the same format the native route writes (TrainState fields)."""
    normalizer, policy, value = params
    ts = TrainState(
        params=ppo_losses.PPONetworkParams(policy=policy, value=value),
        normalizer=normalizer,
        opt_state=None,
        env_steps=int(step),
        iteration=0,
        wall_s=float(wall),
        key=jax.random.PRNGKey(0),
    )
    save_checkpoint(
        run / "checkpoint.pkl",
        ts,
        {"hardware": hardware() + f" | {jax.devices()}", "mjcf_sha256": robot.mjcf_sha256},
    )
    with open(run / "params.pkl", "wb") as f:
        pickle.dump(jax.device_get(params), f)
