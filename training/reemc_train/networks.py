"""The policy and value networks (Brax's PPO networks), built from a run's `PPOConfig`.

Here, not in a trainer, so the exporter and tests build them without a physics backend. With the
privileged critic (`PPOConfig.critic`), observations are Brax's dict and each network reads its
own key: the actor always the contract's 45 numbers.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks

from reemc_train import privileged
from reemc_train.config import PPOConfig


def make_networks(cfg: PPOConfig, obs_size: Any, action_size: int) -> ppo_networks.PPONetworks:
    keys = {}
    if isinstance(obs_size, dict):
        keys = {"policy_obs_key": privileged.ACTOR_KEY, "value_obs_key": privileged.CRITIC_KEY}
    return ppo_networks.make_ppo_networks(
        obs_size,
        action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=cfg.policy_hidden,
        value_hidden_layer_sizes=cfg.value_hidden,
        **keys,
    )


def with_critic_key(normalizer: Any) -> Any:
    """A symmetric run's normaliser (one array) as the privileged critic's dict: the actor's
    statistics kept exactly under its key, the critic's zero mean and unit std until
    `critic_stats` sets them."""
    a, c, p = privileged.ACTOR_KEY, privileged.CRITIC_KEY, privileged.CRITIC_SIZE
    return normalizer.replace(
        mean={a: jnp.asarray(normalizer.mean), c: jnp.zeros(p)},
        summed_variance={a: jnp.asarray(normalizer.summed_variance), c: jnp.zeros(p)},
        std={a: jnp.asarray(normalizer.std), c: jnp.ones(p)},
    )


def critic_stats(normalizer: Any, mean: jax.Array, var: jax.Array) -> Any:
    """The critic's normaliser statistics set to (mean, var), as if the whole count had seen
    them. Brax shares one count between the keys (after 400M steps a new key's statistics would
    never move), kept as a UInt64 of two words where x64 is off."""
    c = normalizer.count
    count = float(c.hi) * 2.0**32 + float(c.lo) if hasattr(c, "hi") else float(c)
    k = privileged.CRITIC_KEY
    return normalizer.replace(
        mean={**normalizer.mean, k: jnp.asarray(mean, jnp.float32)},
        summed_variance={**normalizer.summed_variance, k: jnp.asarray(var, jnp.float32) * count},
        std={**normalizer.std, k: jnp.clip(jnp.sqrt(jnp.asarray(var, jnp.float32)), 1e-6, 1e6)},
    )
