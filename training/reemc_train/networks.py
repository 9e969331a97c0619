"""The policy and value networks (Brax's PPO networks), built from a run's `PPOConfig`.

Here, not in a trainer, so the exporter and tests build them without a physics backend. With the
privileged critic (`PPOConfig.critic`), observations are Brax's dict and each network reads its
own key: the actor always the contract's 45 numbers.
"""

from __future__ import annotations

from typing import Any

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
