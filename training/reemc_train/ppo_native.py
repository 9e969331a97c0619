"""Brax PPO (its networks, losses, normaliser and parameter layout) driven by the native backend.

`brax.training.agents.ppo.train` needs a JAX-traceable environment (MJX). On CPU the native
MuJoCo engine is ~3x faster, so this loop collects experience from `NativeEnv` in Python and runs
Brax's own PPO loss (plus, when asked, the mirror loss of `symmetry`) and SGD, jitted. Parameters
are Brax's `(normalizer, policy, value)` triple, identical to what `ppo.train` returns, so one
exporter serves both routes.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.training import types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as ppo_losses
from brax.training.agents.ppo import networks as ppo_networks

from reemc_train import mdp, privileged, symmetry, widen
from reemc_train.backend_native import NativeEnv
from reemc_train.config import PPOConfig
from reemc_train.networks import critic_stats, make_networks, with_critic_key
from reemc_train.run_folder import TrainState


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.learning_rate))


def obs_shapes(cfg: PPOConfig) -> Any:
    """The observation's shape: the actor's vector, or Brax's dict with the critic's beside it."""
    if cfg.critic == "actor":
        return mdp.OBS_SIZE
    if cfg.critic == "privileged":
        return {
            privileged.ACTOR_KEY: (mdp.OBS_SIZE,),
            privileged.CRITIC_KEY: (privileged.CRITIC_SIZE,),
        }
    raise ValueError(f"critic: 'actor' or 'privileged', got {cfg.critic!r}")


def _obs_spec(shapes: Any) -> Any:
    f32 = jnp.dtype("float32")
    if isinstance(shapes, dict):
        return {k: specs.Array(v, f32) for k, v in shapes.items()}
    return specs.Array((shapes,), f32)


def initial_state(
    net: ppo_networks.PPONetworks,
    optimizer: optax.GradientTransformation,
    obs_size: Any,
    seed: int,
) -> TrainState:
    """A fresh run: initialised networks, an empty observation normaliser, step 0."""
    key = jax.random.PRNGKey(seed)
    key, kp, kv = jax.random.split(key, 3)
    params = ppo_losses.PPONetworkParams(
        policy=net.policy_network.init(kp), value=net.value_network.init(kv)
    )
    return TrainState(
        params=params,
        normalizer=running_statistics.init_state(_obs_spec(obs_size)),
        opt_state=optimizer.init(params),
        env_steps=0,
        iteration=0,
        wall_s=0.0,
        key=key,
    )


def needs_critic(ts: TrainState, cfg: PPOConfig) -> bool:
    """A checkpoint of the symmetric actor-critic resumed with the privileged critic."""
    return cfg.critic == "privileged" and not isinstance(ts.normalizer.mean, dict)


def to_asymmetric(
    ts: TrainState, net: ppo_networks.PPONetworks, optimizer: optax.GradientTransformation
) -> TrainState:
    """Keep the actor and its normaliser; a new value network on the privileged observation.

    The normaliser's count is shared by every key (Brax), and after 400M steps a new key's
    statistics would never move from zero: the critic's are set from the first batch instead
    (`critic_stats`). The optimiser starts afresh: its moments belong to the old value network.
    """
    key, kv = jax.random.split(ts.key)
    params = ppo_losses.PPONetworkParams(policy=ts.params.policy, value=net.value_network.init(kv))
    normalizer = with_critic_key(ts.normalizer)
    return ts._replace(
        params=params, normalizer=normalizer, opt_state=optimizer.init(params), key=key
    )


class CriticStats:
    """Mean and variance of the critic's observation over the batches seen so far (Chan's
    parallel update), kept apart from Brax's normaliser, whose count is shared with the actor's
    400M samples: a new key's statistics set from the first batch alone would be those of robots
    standing at their episodes' start."""

    def __init__(self) -> None:
        self.n, self.mean, self.m2 = 0, None, None

    def add(self, critic_obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        x = np.asarray(critic_obs, np.float64).reshape(-1, critic_obs.shape[-1])
        nb, mb = len(x), x.mean(axis=0)
        m2b = ((x - mb) ** 2).sum(axis=0)
        if self.mean is None:
            self.n, self.mean, self.m2 = nb, mb, m2b
        else:
            n = self.n + nb
            d = mb - self.mean
            self.mean = self.mean + d * nb / n
            self.m2 = self.m2 + m2b + d**2 * self.n * nb / n
            self.n = n
        return jnp.asarray(self.mean, jnp.float32), jnp.asarray(self.m2 / self.n, jnp.float32)


def train(
    env: NativeEnv,
    cfg: PPOConfig,
    total_steps: int,
    seed: int = 0,
    resume: TrainState | None = None,
    on_iteration: Callable[[TrainState, dict[str, float]], None] | None = None,
    deadline: float | None = None,
) -> TrainState:
    """Run PPO until `total_steps` env steps (or the wall-clock `deadline`, a time.time())."""
    obs_size, nu = obs_shapes(cfg), env.robot.nu
    assert env.critic_obs == (cfg.critic == "privileged"), "the env's observations and the critic"
    net = make_networks(cfg, obs_size, nu)
    make_policy = ppo_networks.make_inference_fn(net)
    optimizer = make_optimizer(cfg)
    ts = initial_state(net, optimizer, obs_size, seed) if resume is None else resume
    if widen.layer_sizes(ts.params.policy) != tuple(cfg.policy_hidden):
        print(f"the actor widens to {cfg.policy_hidden}: the same policy, new units learning")
        ts = widen.widen_actor(ts, optimizer, tuple(cfg.policy_hidden))
    fill_critic_stats = needs_critic(ts, cfg)
    if fill_critic_stats:
        print("the privileged critic starts: a new value network, the actor kept")
        ts = to_asymmetric(ts, net, optimizer)
    stats = CriticStats()

    loss_fn = functools.partial(
        ppo_losses.compute_ppo_loss,
        ppo_network=net,
        entropy_cost=cfg.entropy_cost,
        discounting=cfg.discounting,
        reward_scaling=cfg.reward_scaling,
        gae_lambda=cfg.gae_lambda,
        clipping_epsilon=cfg.clipping_epsilon,
        normalize_advantage=True,
    )
    mirror = symmetry.Mirror.of(env.robot)
    actor_key = privileged.ACTOR_KEY if cfg.critic == "privileged" else None

    def loss_with_symmetry(params: Any, normalizer: Any, data: types.Transition, key: jax.Array):
        total, metrics = loss_fn(params, normalizer, data, key)
        return symmetry.add_symmetry_loss(
            total,
            metrics,
            net.policy_network.apply,
            normalizer,
            params,
            data.observation,
            mirror,
            cfg.symmetry_coef,
            actor_key,
        )

    grad_fn = jax.value_and_grad(loss_with_symmetry, has_aux=True)

    @jax.jit
    def act(normalizer: Any, policy_params: Any, obs: jax.Array, key: jax.Array):
        return make_policy((normalizer, policy_params))(obs, key)

    @functools.partial(jax.jit, static_argnames="frozen")
    def update(
        ts_params: Any,
        normalizer: Any,
        opt_state: Any,
        data: types.Transition,
        key: jax.Array,
        frozen: bool = False,
    ):
        normalizer = running_statistics.update(normalizer, data.observation)

        def minibatch(carry: Any, mb: types.Transition):
            params, opt_state, key = carry
            key, k = jax.random.split(key)
            (_, metrics), grads = grad_fn(params, normalizer, mb, k)
            upd, opt_state = optimizer.update(grads, opt_state)
            if frozen:  # the critic warms up: Adam still tracks the actor's gradients
                upd = upd.replace(policy=jax.tree.map(jnp.zeros_like, upd.policy))
            return (optax.apply_updates(params, upd), opt_state, key), metrics

        def epoch(carry: Any, _: Any):
            params, opt_state, key = carry
            key, kperm, kmb = jax.random.split(key, 3)
            shuffled = jax.tree.map(
                lambda x: jax.random.permutation(kperm, x).reshape(
                    (cfg.num_minibatches, -1) + x.shape[1:]
                ),
                data,
            )
            (params, opt_state, _), m = jax.lax.scan(minibatch, (params, opt_state, kmb), shuffled)
            return (params, opt_state, key), m

        (params, opt_state, _), metrics = jax.lax.scan(
            epoch, (ts_params, opt_state, key), None, length=cfg.num_updates_per_batch
        )
        return params, normalizer, opt_state, jax.tree.map(jnp.mean, metrics)

    obs = env.reset()
    steps_per_iter = cfg.num_envs * cfg.unroll_length
    ep_return = np.zeros(cfg.num_envs)
    ep_len = np.zeros(cfg.num_envs)
    while ts.env_steps < total_steps and (deadline is None or time.time() < deadline):
        t0 = time.time()
        key, k_roll, k_upd = jax.random.split(ts.key, 3)
        rows: list[tuple[Any, ...]] = []
        term_sums = {n: 0.0 for n in mdp.REWARD_NAMES}
        done_returns, done_lens, falls, ends = [], [], 0, 0
        t_env = 0.0
        for _t in range(cfg.unroll_length):
            k_roll, k = jax.random.split(k_roll)
            action, extras = act(ts.normalizer, ts.params.policy, obs, k)
            te = time.time()
            next_obs, out = env.step(action)
            t_env += time.time() - te
            rows.append(
                (
                    obs,
                    extras["raw_action"],
                    out.reward,
                    out.done,
                    out.truncated,
                    next_obs,
                    extras["log_prob"],
                    extras["distribution_params"],
                )
            )
            for n in mdp.REWARD_NAMES:
                term_sums[n] += float(jnp.mean(out.terms[n]))
            r = np.asarray(out.reward)
            ended = np.asarray(out.done | out.truncated)
            ep_return += r
            ep_len += 1
            if ended.any():
                done_returns.extend(ep_return[ended].tolist())
                done_lens.extend(ep_len[ended].tolist())
                falls += int(np.asarray(out.done).sum())
                ends += int(ended.sum())
                ep_return[ended] = 0
                ep_len[ended] = 0
            obs = next_obs
        stack = [
            jax.tree.map(lambda *x: jnp.stack(x, axis=1), *c) for c in zip(*rows, strict=True)
        ]  # [B, T, ...]
        o, a, rew, done, trunc, nobs, logp, dist = stack
        data = types.Transition(
            observation=o,
            action=a,
            reward=rew,
            discount=1.0 - done.astype(jnp.float32),
            next_observation=nobs,
            extras={
                "policy_extras": {"raw_action": a, "log_prob": logp, "distribution_params": dist},
                "state_extras": {"truncation": trunc.astype(jnp.float32)},
            },
        )
        frozen = ts.env_steps < cfg.policy_frozen_until
        if fill_critic_stats:
            # over the first batch, and over every batch while the actor is frozen
            mean, var = stats.add(o[privileged.CRITIC_KEY])
            ts = ts._replace(normalizer=critic_stats(ts.normalizer, mean, var))
            fill_critic_stats = frozen
        tu = time.time()
        params, normalizer, opt_state, lm = update(
            ts.params, ts.normalizer, ts.opt_state, data, k_upd, frozen=frozen
        )
        jax.block_until_ready(params)
        t_upd = time.time() - tu
        dt = time.time() - t0
        ts = TrainState(
            params,
            normalizer,
            opt_state,
            ts.env_steps + steps_per_iter,
            ts.iteration + 1,
            ts.wall_s + dt,
            key,
        )
        if cfg.redraw_variants_every and ts.iteration % cfg.redraw_variants_every == 0:
            env.redraw_variants()
        metrics = {
            "env_steps": ts.env_steps,
            "iteration": ts.iteration,
            "wall_s": ts.wall_s,
            "sps": steps_per_iter / dt,
            "t_env_s": t_env,
            "t_update_s": t_upd,
            "reward_per_step": float(jnp.mean(rew)),
            "episode_return": float(np.mean(done_returns)) if done_returns else float("nan"),
            "episode_length": float(np.mean(done_lens)) if done_lens else float("nan"),
            "fall_share": falls / ends if ends else float("nan"),
            "policy_frozen": float(frozen),
            **(env.adr.metrics() if env.adr is not None else {}),
            **{f"loss/{k}": float(v) for k, v in lm.items()},
            **{f"reward/{n}": term_sums[n] / cfg.unroll_length for n in mdp.REWARD_NAMES},
        }
        if on_iteration is not None:
            on_iteration(ts, metrics)
    return ts
