"""The policy and value networks (Brax's PPO networks), built from a run's `PPOConfig`.

Here, not in a trainer, so the exporter and tests build them without a physics backend.
"""

from __future__ import annotations

from brax.training.acme import running_statistics
from brax.training.agents.ppo import networks as ppo_networks

from reemc_train.config import PPOConfig


def make_networks(cfg: PPOConfig, obs_size: int, action_size: int) -> ppo_networks.PPONetworks:
    return ppo_networks.make_ppo_networks(
        obs_size,
        action_size,
        preprocess_observations_fn=running_statistics.normalize,
        policy_hidden_layer_sizes=cfg.policy_hidden,
        value_hidden_layer_sizes=cfg.value_hidden,
    )
