"""The MJX route's data-parallel path (issue 22): Brax's `ppo.train` shards over the local
devices, which is how a user with several GPUs trains. Here two host devices stand in for them
(`--xla_force_host_platform_device_count=2`, set before JAX starts, hence a subprocess): a tiny
configuration with the privileged critic, resumed from a symmetric checkpoint, trains and
exports."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from reemc_train import mdp, privileged
from reemc_train.config import PPOConfig
from reemc_train.networks import make_networks
from reemc_train.ppo_native import initial_state, make_optimizer
from reemc_train.robot import Robot
from reemc_train.run_folder import load_checkpoint, save_checkpoint


def test_two_devices_train_the_privileged_critic_and_export(tmp_path: Path, robot: Robot) -> None:
    run = tmp_path / "run"
    cfg = PPOConfig()
    net = make_networks(cfg, mdp.OBS_SIZE, robot.nu)
    ts0 = initial_state(net, make_optimizer(cfg), mdp.OBS_SIZE, seed=0)
    save_checkpoint(run / "checkpoint.pkl", ts0._replace(env_steps=1000, wall_s=10.0), {})
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    env.pop("JAX_PLATFORMS", None)
    cmd = [
        sys.executable,
        "-m",
        "reemc_train.train",
        "--profile",
        "gpu-tiny",
        "--run",
        str(run),
        "--critic",
        "privileged",
        "--dr",
        "box",
        "--symmetry",
        "1.0",
        "--quiet",
        "--steps",
        "2280",
        "--export",
        str(tmp_path / "pol"),
    ]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1500)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "the privileged critic starts" in p.stdout
    # the mirror loss rides in Brax's PPO loss, on both devices (a Brax that stopped building
    # its loss from losses.compute_ppo_loss would have failed the run)
    assert "the mirror loss (weight 1) is added to Brax's PPO loss" in p.stdout
    # it ran on both devices
    assert (run / "hardware.txt").read_text().count("CpuDevice") == 2
    ts, _ = load_checkpoint(run / "checkpoint.pkl")
    assert ts.env_steps == 2280
    assert isinstance(ts.normalizer.mean, dict)
    crit = np.asarray(ts.normalizer.std[privileged.CRITIC_KEY])
    assert crit.shape == (privileged.CRITIC_SIZE,) and np.all(np.isfinite(crit))
    assert ts.params.value["params"]["hidden_0"]["kernel"].shape[0] == privileged.CRITIC_SIZE
    # the actor trained from the checkpoint's (Brax's params, gathered from the devices)
    with open(run / "params.pkl", "rb") as f:
        _, policy, _ = pickle.load(f)
    moved = jax.tree.map(
        lambda a, b: float(np.max(np.abs(np.asarray(a) - np.asarray(b)))), policy, ts0.params.policy
    )
    assert max(jax.tree.leaves(moved)) > 0.0
    # and the export is the contract's: 45 inputs, the actor's normaliser only
    meta = json.loads((tmp_path / "pol" / "policy.json").read_text())
    assert meta["network"]["input_size"] == mdp.OBS_SIZE
    vectors = json.loads((tmp_path / "pol" / "test_vectors.json").read_text())
    assert np.asarray(vectors["obs"]).shape[1] == mdp.OBS_SIZE
    np.testing.assert_allclose(
        np.asarray(vectors["obs"][1]), np.asarray(ts.normalizer.mean[privileged.ACTOR_KEY]), 1e-6
    )


def test_brax_s_loss_with_the_mirror_term_is_ppo_s_plus_the_weighted_mirror_loss(
    robot: Robot,
) -> None:
    """`mirror_loss_in_brax` adds exactly coef x `symmetry.symmetry_loss` (the native route's
    term) to Brax's PPO loss while it is active, and puts Brax's own back after."""
    import jax.numpy as jnp
    from brax.training import types
    from brax.training.acme import running_statistics, specs
    from brax.training.agents.ppo import losses as ppo_losses

    from reemc_train import symmetry
    from reemc_train.backend_mjx import mirror_loss_in_brax

    cfg = PPOConfig(policy_hidden=(16,), value_hidden=(16,), critic="privileged")
    sizes = {
        privileged.ACTOR_KEY: (mdp.OBS_SIZE,),
        privileged.CRITIC_KEY: (privileged.CRITIC_SIZE,),
    }
    net = make_networks(cfg, sizes, robot.nu)
    from brax.training.agents.ppo.losses import PPONetworkParams

    k = jax.random.split(jax.random.PRNGKey(3), 8)
    params = PPONetworkParams(net.policy_network.init(k[0]), net.value_network.init(k[1]))
    norm = running_statistics.init_state({n: specs.Array(v, jnp.float32) for n, v in sizes.items()})
    b, t = 4, 5
    obs = {n: jax.random.normal(k[2], (b, t, *v)) for n, v in sizes.items()}
    data = types.Transition(
        observation=obs,
        action=jax.random.normal(k[3], (b, t, robot.nu)),
        reward=jax.random.normal(k[4], (b, t)),
        discount=jnp.ones((b, t)),
        next_observation=obs,
        extras={
            "state_extras": {"truncation": jnp.zeros((b, t))},
            "policy_extras": {
                "raw_action": jax.random.normal(k[5], (b, t, robot.nu)),
                "log_prob": jax.random.normal(k[6], (b, t)),
                "distribution_params": jax.random.normal(k[6], (b, t, 2 * robot.nu)),
            },
        },
    )
    brax_own = ppo_losses.compute_ppo_loss
    args = (params, norm, data, k[7])
    base, _ = brax_own(*args, ppo_network=net)
    mirror = symmetry.Mirror.of(robot)
    sym = symmetry.symmetry_loss(
        net.policy_network.apply, norm, params.policy, obs, mirror, privileged.ACTOR_KEY
    )
    assert float(sym) > 0.0
    with mirror_loss_in_brax(robot, 0.5, privileged.ACTOR_KEY):
        total, metrics = ppo_losses.compute_ppo_loss(*args, ppo_network=net)
    assert float(total) == pytest.approx(float(base) + 0.5 * float(sym), rel=1e-5)
    assert float(metrics["symmetry_loss"]) == pytest.approx(float(sym))
    assert ppo_losses.compute_ppo_loss is brax_own
    with mirror_loss_in_brax(robot, 0.0, privileged.ACTOR_KEY):  # weight 0: Brax's own, as is
        assert ppo_losses.compute_ppo_loss is brax_own
    # a trainer that never built its loss from that name: the run must not pass as mirrored
    with pytest.raises(RuntimeError, match="mirror loss was not charged"):
        with mirror_loss_in_brax(robot, 1.0, None):
            pass
