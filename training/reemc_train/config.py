"""Run configuration: the training profiles, PPO settings, and reading them back from JSON.

A leaf module (only `mdp` below it): the exporter, the evaluator and both backends read a run's
configuration without loading a physics backend or the training CLI.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from reemc_train import mdp

PROFILES: dict[str, dict[str, Any]] = {
    # the paper: Brax PPO on MJX, 8192 envs, 200M steps, 4x128 policy and value networks
    "gpu": {
        "backend": "mjx",
        "num_envs": 8192,
        "steps": 200e6,
        "num_minibatches": 32,
        "unroll_length": 20,
        "num_updates_per_batch": 4,
        "batch_size": 256,
        "num_evals": 20,
        "num_eval_envs": 128,
    },
    # the GPU route shrunk until it runs on a CPU in minutes: tests the device script's path
    "gpu-tiny": {
        "backend": "mjx",
        "num_envs": 16,
        "steps": 16 * 4 * 5 * 4,
        "num_minibatches": 4,
        "unroll_length": 5,
        "num_updates_per_batch": 2,
        "batch_size": 16,
        "num_evals": 2,
        "num_eval_envs": 4,
        "episode_length": 40,
    },
    # 2 cores: native MuJoCo physics, Brax PPO losses
    "cpu": {
        "backend": "native",
        "num_envs": 1024,
        "steps": 60e6,
        "num_minibatches": 4,
        "unroll_length": 20,
        "num_updates_per_batch": 4,
    },
    "smoke": {
        "backend": "native",
        "num_envs": 64,
        "steps": 64 * 20 * 8,
        "num_minibatches": 4,
        "unroll_length": 20,
        "num_updates_per_batch": 4,
    },
}


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    num_envs: int = 1024
    unroll_length: int = 20
    num_minibatches: int = 4
    num_updates_per_batch: int = 4
    learning_rate: float = 3e-4
    entropy_cost: float = 5e-3
    discounting: float = 0.97
    gae_lambda: float = 0.95
    clipping_epsilon: float = 0.2
    max_grad_norm: float = 1.0
    reward_scaling: float = 1.0
    policy_hidden: tuple[int, ...] = (128, 128, 128, 128)  # paper: 4 x 128 for both nets
    value_hidden: tuple[int, ...] = (128, 128, 128, 128)
    nthread: int = 2
    redraw_variants_every: int = 50  # iterations
    # the value network's input: "actor" (the actor's 45 numbers, the paper's and v1's) or
    # "privileged" (the asymmetric actor-critic: `privileged.CRITIC_SEGMENTS`, training only)
    critic: str = "actor"
    # the policy's parameters stay as they are until this many env steps (a new critic warms up
    # on the actor's own experience before its advantages move the actor); 0: never frozen
    policy_frozen_until: int = 0
    # weight of the mirror loss (`symmetry.symmetry_loss`; both trainers, on MJX added to Brax's
    # loss by `backend_mjx.mirror_loss_in_brax`): the policy's mean at the mirrored observation
    # should be the mirror of its mean; 0: not charged (the native trainer still logs it)
    symmetry_coef: float = 0.0


def config_dict(env_cfg: mdp.EnvConfig, ppo_cfg: PPOConfig, prof: dict[str, Any]) -> dict[str, Any]:
    return {"env": dataclasses.asdict(env_cfg), "ppo": dataclasses.asdict(ppo_cfg), "profile": prof}


def _tuples(d: dict[str, Any]) -> dict[str, Any]:
    """JSON gives lists where the frozen config dataclasses hold tuples."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def env_config_from_dict(d: dict[str, Any]) -> mdp.EnvConfig:
    d = dict(d)
    d["clock"] = mdp.GaitClock(**d["clock"])
    d["rewards"] = mdp.RewardWeights(**d["rewards"])
    d["dr"] = mdp.DomainRandomization(**_tuples(d["dr"]))
    # configurations written before the standing gate existed trained without it
    d.setdefault("stand_at_zero_command", False)
    return mdp.EnvConfig(**_tuples(d))


def ppo_config_from_dict(d: dict[str, Any]) -> PPOConfig:
    return PPOConfig(**_tuples(d))


# EnvConfig fields `--set` may change in a run: scalars that shape rewards or commands. Changing
# the observation, clock or action would break the policy being trained, so those are refused.
SETTABLE_ENV = (
    "tracking_sigma",
    "stand_still_threshold",
    "stand_at_zero_command",
    "cmd_zero_prob",
    "cmd_axis_zero_prob",
    "cmd_extreme_prob",
    "base_height_target",
    "cmd_change_s",
    "feet_cross_needs_overlap",
)

# DomainRandomization fields `--set dr.KEY=VALUE` may change: how the box is drawn, not what the
# policy observes
SETTABLE_DR = (
    "box_full_prob",
    "box_inner",
    "push_velocity",
    "box_mixture",
    "encoder_offset_rad",
)


def parse_value(what: str, text: str, current: Any) -> Any:
    """`text` as the type of `current`; `what` names the option and key in errors."""
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise SystemExit(f"{what}: expected true or false, got {text!r}")
        return text.lower() in ("true", "1")
    if isinstance(current, tuple):  # a range or shares: as many numbers, comma-separated
        parts = text.split(",")
        if len(parts) != len(current):
            raise SystemExit(
                f"{what}: expected {len(current)} comma-separated numbers, got {text!r}"
            )
        vals = tuple(parse_value(what, t, 0.0) for t in parts)
        if any(v < 0.0 for v in vals):
            raise SystemExit(f"{what}: negative values, got {text!r}")
        return vals
    if current is None:
        raise SystemExit(
            f"{what}: this run does not use the setting (it is off), so it cannot be set"
        )
    try:
        return float(text)
    except ValueError:
        raise SystemExit(f"{what}: expected a number, got {text!r}") from None
