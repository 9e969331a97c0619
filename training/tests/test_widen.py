"""A widened actor starts as the trained one and can learn; the CLI records it; the contract
carries it."""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.acme import running_statistics

from reemc_train import contract, privileged, widen
from reemc_train.config import PPOConfig
from reemc_train.mdp_types import OBS_SIZE
from reemc_train.networks import make_networks
from reemc_train.ppo_native import _obs_spec, initial_state, make_optimizer, obs_shapes
from reemc_train.train import main as train_main

NARROW = (32, 32, 32)
WIDE = (48, 64, 40)


def _state(hidden: tuple[int, ...]):
    cfg = PPOConfig(policy_hidden=hidden, value_hidden=(16,), critic="privileged")
    net = make_networks(cfg, obs_shapes(cfg), 12)
    opt = make_optimizer(cfg)
    ts = initial_state(net, opt, obs_shapes(cfg), seed=0)
    # a normaliser that has seen something, so the check covers it too
    k1, k2 = jax.random.split(jax.random.PRNGKey(5))
    seen = {
        privileged.ACTOR_KEY: 2.0 * jax.random.normal(k1, (256, OBS_SIZE)) + 0.5,
        privileged.CRITIC_KEY: jax.random.normal(k2, (256, privileged.CRITIC_SIZE)),
    }
    norm = running_statistics.update(
        running_statistics.init_state(_obs_spec(obs_shapes(cfg))), seen
    )
    return ts._replace(normalizer=norm), net, opt


def _obs(n: int = 64):
    k1, k2 = jax.random.split(jax.random.PRNGKey(9))
    return {
        privileged.ACTOR_KEY: jax.random.normal(k1, (n, OBS_SIZE)),
        privileged.CRITIC_KEY: jax.random.normal(k2, (n, privileged.CRITIC_SIZE)),
    }


def test_the_wider_actor_computes_what_the_narrow_one_did() -> None:
    ts, net, opt = _state(NARROW)
    wide_ts = widen.widen_actor(ts, opt, WIDE)
    assert widen.layer_sizes(wide_ts.params.policy) == WIDE
    wide_net = make_networks(
        PPOConfig(policy_hidden=WIDE, value_hidden=(16,), critic="privileged"),
        obs_shapes(PPOConfig(critic="privileged")),
        12,
    )
    obs = _obs()
    before = net.policy_network.apply(ts.normalizer, ts.params.policy, obs)
    after = wide_net.policy_network.apply(wide_ts.normalizer, wide_ts.params.policy, obs)
    np.testing.assert_allclose(np.asarray(after), np.asarray(before), atol=1e-6)
    # the value network, normaliser and counts are the run's own
    assert wide_ts.env_steps == ts.env_steps and wide_ts.params.value is ts.params.value
    # Adam's moments of the old weights carried over, the new ones at zero, the count kept
    old_mu = ts.opt_state[1][0].mu.policy["params"]["hidden_1"]["kernel"]
    new_mu = wide_ts.opt_state[1][0].mu.policy["params"]["hidden_1"]["kernel"]
    assert new_mu.shape == (48, 64)
    np.testing.assert_array_equal(np.asarray(new_mu[:32, :32]), np.asarray(old_mu))
    assert not np.any(np.asarray(new_mu[32:, :])) and not np.any(np.asarray(new_mu[:, 32:]))
    assert int(wide_ts.opt_state[1][0].count) == int(ts.opt_state[1][0].count)


def test_the_new_units_learn_from_the_first_step() -> None:
    ts, _, opt = _state(NARROW)
    wide_ts = widen.widen_actor(ts, opt, WIDE)
    cfg = PPOConfig(policy_hidden=WIDE, value_hidden=(16,), critic="privileged")
    net = make_networks(cfg, obs_shapes(cfg), 12)
    obs = _obs()

    def loss(policy):
        return jnp.mean(net.policy_network.apply(wide_ts.normalizer, policy, obs)[:, :12] ** 2)

    g = jax.grad(loss)(wide_ts.params.policy)["params"]
    # the weights leaving the new units of the last hidden layer: zero, with a gradient
    out = wide_ts.params.policy["params"]["hidden_3"]["kernel"]
    assert not np.any(np.asarray(out[32:]))
    assert np.abs(np.asarray(g["hidden_3"]["kernel"][32:])).sum() > 0.0
    # and their incoming weights were drawn, not zero (else every new unit would be the same)
    inc = np.asarray(wide_ts.params.policy["params"]["hidden_1"]["kernel"][:, 32:])
    assert np.all(np.abs(inc).sum(axis=0) > 0.0)
    assert len({tuple(np.round(c, 6)) for c in inc.T}) == inc.shape[1]


def test_widening_only_adds_units_at_the_same_depth() -> None:
    ts, _, _ = _state(NARROW)
    with pytest.raises(ValueError, match="only adds"):
        widen.widen_mlp(ts.params.policy, (16, 32, 32), jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="depth"):
        widen.widen_mlp(ts.params.policy, (32, 32), jax.random.PRNGKey(0))
    same = widen.embed({"a": jnp.ones(3)}, {"a": jnp.zeros(3)})
    np.testing.assert_array_equal(np.asarray(same["a"]), np.ones(3))


def test_a_widened_run_exports_the_same_policy_and_says_so(tmp_path: Path, monkeypatch) -> None:
    run = tmp_path / "run"
    base = ["--profile", "smoke", "--run", str(run), "--quiet", "--no-dr"]
    train_main([*base, "--steps", str(64 * 20 * 2), "--export", str(tmp_path / "narrow")])
    hidden = json.loads((run / "config.json").read_text())["ppo"]["policy_hidden"]
    wide = [h + 32 for h in hidden]
    monkeypatch.setenv("REEMC_CHANGE_NOTE", "capacity")
    # at the checkpoint's own steps: widened and saved, no update yet
    arg = ",".join(map(str, wide))
    steps = str(64 * 20 * 2)
    train_main([*base, "--steps", steps, "--actor-hidden", arg, "--export", str(tmp_path / "wide")])
    entry = json.loads((run / "changes.json").read_text())[-1]
    assert entry["ppo"] == {"policy_hidden": [hidden, wide]} and entry["note"] == "capacity"
    narrow = contract.load_policy(tmp_path / "narrow")
    wider = contract.load_policy(tmp_path / "wide")
    assert wider.meta["network"]["hidden_sizes"] == wide
    x = np.random.default_rng(0).normal(size=(32, OBS_SIZE)).astype(np.float32)
    np.testing.assert_allclose(wider.action(x), narrow.action(x), atol=1e-5)
    # and it trains on from there
    train_main([*base, "--steps", str(64 * 20 * 3)])
    assert len(list(csv.DictReader(open(run / "metrics.csv")))) == 3
    # its checkpoint carried alone into a new run (the device script's RESUME) keeps its sizes
    carried = tmp_path / "carried"
    carried.mkdir()
    shutil.copy2(run / "checkpoint.pkl", carried / "checkpoint.pkl")
    train_main(
        [*base[:2], "--run", str(carried), "--quiet", "--no-dr", "--steps", str(64 * 20 * 4)]
    )
    assert json.loads((carried / "config.json").read_text())["ppo"]["policy_hidden"] == wide
    with pytest.raises(SystemExit, match="narrower"):
        train_main([*base, "--steps", str(64 * 20 * 3), "--actor-hidden", "8,8,8,8"])
