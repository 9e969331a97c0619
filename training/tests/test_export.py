"""Exporter round trip: the exported files reproduce Brax's own inference function."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.agents.ppo import networks as ppo_networks

from reemc_train import mdp
from reemc_train.config import PPOConfig
from reemc_train.contract import ContractError, load_policy
from reemc_train.export import random_params, write_policy
from reemc_train.networks import make_networks
from reemc_train.robot import Robot

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, tuple]:
    out = tmp_path_factory.mktemp("policy")
    params = random_params(PPOConfig(), seed=3)
    write_policy(out, params, mdp.EnvConfig(), PPOConfig(), {"note": "test"})
    return out, params


def test_numpy_policy_matches_brax_inference(exported, robot: Robot) -> None:
    out, params = exported
    pol = load_policy(out, list(robot.joint_names), robot.mjcf_sha256)
    net = make_networks(PPOConfig(), mdp.OBS_SIZE, 12)
    infer = ppo_networks.make_inference_fn(net)((params[0], params[1]), deterministic=True)
    obs = np.random.default_rng(0).normal(size=(200, 45)).astype(np.float32) * 3
    ref, _ = jax.jit(infer)(jnp.asarray(obs), jax.random.PRNGKey(0))
    assert np.max(np.abs(pol.action(obs) - np.asarray(ref))) < 1e-5


def test_test_vectors_reproduced(exported) -> None:
    out, _ = exported
    pol = load_policy(out)
    tv = json.loads((out / "test_vectors.json").read_text())
    obs, act, tgt = (np.asarray(tv[k], np.float32) for k in ("obs", "action", "target"))
    assert len(obs) >= 32
    assert np.max(np.abs(pol.action(obs) - act)) <= tv["tolerance"]
    assert np.max(np.abs(pol.target(act) - tgt)) <= 1e-6
    # the vectors exercise saturation and real spread, not only zeros
    assert np.max(np.abs(act)) > 0.9 and np.std(act) > 0.1


def test_contract_content(exported, robot: Robot) -> None:
    out, _ = exported
    c = json.loads((out / "policy.json").read_text())
    assert [j["name"] for j in c["joints"]] == list(robot.joint_names)
    assert np.allclose([j["default"] for j in c["joints"]], robot.default_q)
    assert sum(s["size"] for s in c["observation"]["segments"]) == 45
    assert c["commands"]["lower"] == [-0.3, -0.3, -0.5] and c["commands"]["upper"] == [
        1.0,
        0.3,
        0.5,
    ]
    assert c["commands"]["scale"] == [2.0, 2.0, 0.25]
    assert c["control_period_s"] == 0.02
    assert c["mjcf"]["sha256"] == robot.mjcf_sha256
    assert (REPO / c["mjcf"]["file"]).is_file()
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["reward_weights"]["lin_vel_tracking"] == 3.0


def test_shipped_random_policy_is_current(robot: Robot) -> None:
    """weights/random_init is what the Rust node is built against: it must load here."""
    pol = load_policy(REPO / "weights/random_init", list(robot.joint_names), robot.mjcf_sha256)
    tv = json.loads((REPO / "weights/random_init/test_vectors.json").read_text())
    assert (
        np.max(np.abs(pol.action(np.asarray(tv["obs"], np.float32)) - np.asarray(tv["action"])))
        < 1e-5
    )


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_bad_contracts_are_refused_with_a_reason(exported, tmp_path: Path, robot: Robot) -> None:
    out, _ = exported
    cases = {
        "version": (lambda c: c.update(format_version=99), "format_version"),
        "dup": (lambda c: c["joints"][1].update(name=c["joints"][0]["name"]), "duplicate"),
        "limits": (lambda c: c["joints"][0].update(lower=5.0), "limits"),
        "sizes": (lambda c: c["observation"]["segments"][0].update(size=2), "segments"),
    }
    for name, (mutate, msg) in cases.items():
        d = _copy(out, tmp_path / name)
        c = json.loads((d / "policy.json").read_text())
        mutate(c)
        (d / "policy.json").write_text(json.dumps(c))
        with pytest.raises(ContractError, match=msg):
            load_policy(d)
    with pytest.raises(ContractError, match="joint set mismatch"):
        load_policy(out, list(robot.joint_names[:11]) + ["arm_left_1_joint"])
    with pytest.raises(ContractError, match="MJCF mismatch"):
        load_policy(out, None, "0" * 64)
    d = _copy(out, tmp_path / "corrupt")
    (d / "policy.safetensors").write_bytes(b"\x00" * 100)
    with pytest.raises(ContractError, match="safetensors"):
        load_policy(d)
    with pytest.raises(ContractError, match="not found"):
        load_policy(tmp_path / "nowhere")
