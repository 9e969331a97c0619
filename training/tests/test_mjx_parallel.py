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
        "--quiet",
        "--steps",
        "2280",
        "--export",
        str(tmp_path / "pol"),
    ]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1500)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "the privileged critic starts" in p.stdout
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
