"""Brax PPO (its networks, losses, normaliser and parameter layout) driven by the native backend.

`brax.training.agents.ppo.train` needs a JAX-traceable environment (MJX). On CPU the native
MuJoCo engine is ~3x faster, so this loop collects experience from `NativeEnv` in Python and runs
Brax's own PPO loss and SGD, jitted. Parameters are Brax's `(normalizer, policy, value)` triple,
identical to what `ppo.train` returns, so one exporter serves both routes.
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

from reemc_train import mdp
from reemc_train.backend_native import NativeEnv
from reemc_train.config import PPOConfig
from reemc_train.networks import make_networks
from reemc_train.run_folder import TrainState


def make_optimizer(cfg: PPOConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.learning_rate))


def initial_state(
    net: ppo_networks.PPONetworks,
    optimizer: optax.GradientTransformation,
    obs_size: int,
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
        normalizer=running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32"))),
        opt_state=optimizer.init(params),
        env_steps=0,
        iteration=0,
        wall_s=0.0,
        key=key,
    )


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
    obs_size, nu = mdp.OBS_SIZE, env.robot.nu
    net = make_networks(cfg, obs_size, nu)
    make_policy = ppo_networks.make_inference_fn(net)
    optimizer = make_optimizer(cfg)
    ts = initial_state(net, optimizer, obs_size, seed) if resume is None else resume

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
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    @jax.jit
    def act(normalizer: Any, policy_params: Any, obs: jax.Array, key: jax.Array):
        return make_policy((normalizer, policy_params))(obs, key)

    @jax.jit
    def update(
        ts_params: Any, normalizer: Any, opt_state: Any, data: types.Transition, key: jax.Array
    ):
        normalizer = running_statistics.update(normalizer, data.observation)

        def minibatch(carry: Any, mb: types.Transition):
            params, opt_state, key = carry
            key, k = jax.random.split(key)
            (_, metrics), grads = grad_fn(params, normalizer, mb, k)
            upd, opt_state = optimizer.update(grads, opt_state)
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
        stack = [jnp.stack(c, axis=1) for c in zip(*rows, strict=True)]  # [B, T, ...]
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
        tu = time.time()
        params, normalizer, opt_state, lm = update(
            ts.params, ts.normalizer, ts.opt_state, data, k_upd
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
            **{f"loss/{k}": float(v) for k, v in lm.items()},
            **{f"reward/{n}": term_sums[n] / cfg.unroll_length for n in mdp.REWARD_NAMES},
        }
        if on_iteration is not None:
            on_iteration(ts, metrics)
    return ts
