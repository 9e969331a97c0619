"""A wider actor that starts as the trained one: function-preserving widening (Net2Net, Chen et
al. 2016, the "zero outgoing weights" form).

Every hidden layer gets new units. Their incoming weights are drawn as Brax draws a fresh layer
(LeCun uniform), their bias is zero, and every weight leaving them is zero, so the wider network
computes exactly what the narrow one did at the first step. The gradient on those zero weights is
the new unit's activation times the layer's error, not zero, so they learn from the first update
on. The optimiser keeps its moments for the old weights; the new ones start at zero, as a fresh
Adam would.

The contract's MLP form does not change: only `network.hidden_sizes` in policy.json does, and
the node reads it from there.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from brax.training.agents.ppo import losses as ppo_losses

from reemc_train.run_folder import TrainState


def layer_sizes(policy_params: Any) -> tuple[int, ...]:
    """The hidden sizes of a Brax MLP's parameters (`hidden_0` ... `hidden_n`)."""
    layers = policy_params["params"]
    n = len(layers)
    return tuple(int(layers[f"hidden_{i}"]["kernel"].shape[1]) for i in range(n - 1))


def refusal(old: tuple[int, ...], sizes: tuple[int, ...]) -> str | None:
    """Why a trained actor of hidden sizes `old` cannot widen to `sizes` (None: it can)."""
    if len(sizes) != len(old):
        return f"widening keeps the depth: {len(old)} hidden layers, asked {len(sizes)}"
    if any(n < o for n, o in zip(sizes, old, strict=True)):
        return f"widening only adds units, none narrower: from {old} to {sizes}"
    return None


def widen_mlp(policy_params: Any, sizes: tuple[int, ...], key: jax.Array) -> Any:
    """`policy_params` with hidden sizes `sizes`, computing the same function."""
    why = refusal(layer_sizes(policy_params), sizes)
    if why is not None:
        raise ValueError(why)
    layers = policy_params["params"]
    out: dict[str, Any] = {}
    init = jax.nn.initializers.lecun_uniform()
    for i in range(len(layers)):
        k_old = layers[f"hidden_{i}"]["kernel"]
        b_old = layers[f"hidden_{i}"]["bias"]
        fan_in = k_old.shape[0] if i == 0 else sizes[i - 1]
        fan_out = k_old.shape[1] if i == len(layers) - 1 else sizes[i]
        key, k = jax.random.split(key)
        # new units' incoming weights drawn; rows from the previous layer's new units are zero
        kernel = init(k, (fan_in, fan_out), k_old.dtype)
        kernel = kernel.at[k_old.shape[0] :, : k_old.shape[1]].set(0.0)
        kernel = kernel.at[: k_old.shape[0], : k_old.shape[1]].set(k_old)
        if i == len(layers) - 1:  # the output layer: nothing new may reach the action
            kernel = kernel.at[k_old.shape[0] :, :].set(0.0)
        bias = jnp.zeros((fan_out,), b_old.dtype).at[: b_old.shape[0]].set(b_old)
        out[f"hidden_{i}"] = {"kernel": kernel, "bias": bias}
    return {"params": out}


def embed(old: Any, new: Any) -> Any:
    """`new` with `old`'s values in each leaf's leading corner (old shapes fit inside new ones)."""

    def one(o: Any, n: Any) -> Any:
        o, n = jnp.asarray(o), jnp.asarray(n)
        if o.shape == n.shape:
            return o
        return n.at[tuple(slice(0, d) for d in o.shape)].set(o)

    return jax.tree.map(one, old, new)


def widen_actor(
    ts: TrainState, optimizer: optax.GradientTransformation, sizes: tuple[int, ...]
) -> TrainState:
    """The run's state with its actor widened to `sizes`: the same policy, the value network,
    normaliser and step counts kept, the optimiser's moments carried over."""
    key, k = jax.random.split(ts.key)
    policy = widen_mlp(ts.params.policy, sizes, k)
    params = ppo_losses.PPONetworkParams(policy=policy, value=ts.params.value)
    zeros = jax.tree.map(jnp.zeros_like, optimizer.init(params))
    return ts._replace(params=params, opt_state=embed(ts.opt_state, zeros), key=key)
