"""Export Brax PPO parameters as the policy contract (docs/CONTRACT.md).

    reemc-export --run training/runs/reemc_walk_v2/release_570.2M --out weights/reemc_walk_v2 \
        --name reemc_walk_v2                             # the shipped policy
    reemc-export --random --out weights/random_init      # randomly initialised, for integration

Test vectors are computed with Brax's own deterministic inference function, so a reader that
reproduces them reproduces training's policy.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import networks as ppo_networks
from safetensors.numpy import save_file
from sim_bridge.model import MODEL_PATH

from reemc_train import mdp, privileged
from reemc_train.config import PPOConfig, env_config_from_dict, ppo_config_from_dict
from reemc_train.networks import make_networks
from reemc_train.robot import Robot, load_robot
from reemc_train.robot_state import robot_consts
from reemc_train.run_folder import (
    brax_params,
    git_commit,
    load_checkpoint,
    plot_curves,
    read_changes,
    warmup_iterations,
)

FORMAT = "reemc-walk-policy"
FORMAT_VERSION = 1
REPO_ROOT = Path(__file__).resolve().parents[2]


def contract(robot: Robot, cfg: mdp.EnvConfig, ppo: PPOConfig, name: str) -> dict[str, Any]:
    joints = [
        {
            "name": n,
            "default": float(robot.default_q[i]),
            "lower": float(robot.lower[i]),
            "upper": float(robot.upper[i]),
            "action_scale": float(cfg.action_scale[i]),
            "kp": float(robot.kp[i]),
            "kd": float(robot.kd[i]),
            "effort_limit": float(robot.effort_limit[i]),
        }
        for i, n in enumerate(robot.joint_names)
    ]
    c = cfg.clock
    scales: dict[str, list[float]] = {
        "yaw_rate": [cfg.yaw_rate_obs_scale],
        "command": list(cfg.cmd_obs_scale),
    }
    raw = {
        "yaw_rate": "imu angular_velocity.z, base_link frame (rad/s)",
        "projected_gravity": "R(q_imu)^T * (0, 0, -1), q_imu = base orientation in world",
        "command": "clamped (vx, vy, yaw_rate) command",
        "joint_pos": "joint positions in policy order, matched by name",
        "joint_vel": "joint velocities in policy order (rad/s)",
        "last_action": "previous a = tanh(loc) (zeros on the first policy tick)",
        "clock": "gait_clock.inputs",
    }
    segments = []
    for seg, size in mdp.OBS_SEGMENTS:
        s: dict[str, Any] = {
            "name": seg,
            "size": size,
            "scale": scales.get(seg, [1.0]),
            "raw": raw[seg],
        }
        if seg == "joint_pos":
            s["offset"] = "default"
        segments.append(s)
    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "name": name,
        "mjcf": {
            "file": str(MODEL_PATH.resolve().relative_to(REPO_ROOT)),
            "sha256": robot.mjcf_sha256,
        },
        "control_period_s": robot.control_period_s,
        "joints": joints,
        "action": {
            "size": robot.nu,
            "transform": "tanh_mean",
            "target": "default + action_scale * a, then clamped to [lower, upper]",
        },
        "gait_clock": {
            "double_support_s": c.double_support_s,
            "single_support_s": c.single_support_s,
            "cycle_s": c.cycle_s,
            "phase": "phi = (k * control_period_s / cycle_s) mod 1, k = control ticks since "
            "WALKING began (k = 0 on the first policy tick)",
            "schedule": "phi in [0, d) double support; [d, 0.5) left swing; [0.5, 0.5 + d) "
            "double support; [0.5 + d, 1) right swing; d = double_support_s / cycle_s",
            "inputs": ["sin(2*pi*phi)", "cos(2*pi*phi)"],
        },
        "commands": {
            "names": ["vx", "vy", "yaw_rate"],
            "lower": list(cfg.cmd_lower),
            "upper": list(cfg.cmd_upper),
            "scale": list(cfg.cmd_obs_scale),
        },
        "observation": {
            "size": mdp.OBS_SIZE,
            "segments": segments,
            "normalizer": {"mean": "obs_mean", "std": "obs_std", "formula": "(obs - mean) / std"},
        },
        "network": {
            "input_size": mdp.OBS_SIZE,
            "hidden_sizes": list(ppo.policy_hidden),
            "output_size": robot.nu,
            "activation": "silu",
            "layers": [f"hidden_{i}" for i in range(len(ppo.policy_hidden) + 1)],
            "tensor_layout": "<layer>.kernel [in, out], <layer>.bias [out]; y = x @ kernel + bias",
        },
        "safety_hints": {
            "min_base_height_m": cfg.min_base_height,
            "max_tilt_rad": cfg.max_tilt_rad,
        },
    }


def tensors(params: tuple[Any, Any, Any], nu: int) -> dict[str, np.ndarray]:
    normalizer, policy, _ = params
    out = {
        "obs_mean": np.asarray(normalizer.mean, np.float32),
        "obs_std": np.asarray(normalizer.std, np.float32),
    }
    layers = policy["params"]
    last = max(int(k.split("_")[1]) for k in layers)
    for k, v in layers.items():
        kernel, bias = np.asarray(v["kernel"], np.float32), np.asarray(v["bias"], np.float32)
        if int(k.split("_")[1]) == last:  # keep the 12 loc columns; the std half is not needed
            kernel, bias = kernel[:, :nu], bias[:nu]
        out[f"{k}.kernel"] = np.ascontiguousarray(kernel)
        out[f"{k}.bias"] = np.ascontiguousarray(bias)
    return out


def test_vectors(
    params: tuple[Any, Any, Any], ppo: PPOConfig, robot: Robot, cfg: mdp.EnvConfig, n: int = 64
) -> dict[str, Any]:
    """Observations spread like training's (normaliser statistics, plus edge cases) and the
    actions Brax's deterministic inference function gives for them."""
    net = make_networks(ppo, mdp.OBS_SIZE, robot.nu)
    policy = ppo_networks.make_inference_fn(net)((params[0], params[1]), deterministic=True)
    rng = np.random.default_rng(1234)
    mean, std = np.asarray(params[0].mean), np.asarray(params[0].std)
    obs = mean + std * rng.normal(size=(n, mdp.OBS_SIZE))
    obs[0] = 0.0
    obs[1] = mean
    obs[2] = mean + 4.0 * std  # far tail: exercises saturation of tanh
    obs = obs.astype(np.float32)
    action, _ = jax.jit(policy)(jnp.asarray(obs), jax.random.PRNGKey(0))
    action = np.asarray(action)
    target = np.asarray(
        jax.vmap(lambda a: mdp.action_to_target(robot_consts(robot, cfg), a))(action)
    )
    return {
        "obs": obs.tolist(),
        "action": action.tolist(),
        "target": target.tolist(),
        "tolerance": 1e-5,
        "computed_by": "reemc_train.export (brax ppo make_inference_fn, deterministic=True)",
    }


def actor_params(params: tuple[Any, Any, Any]) -> tuple[Any, Any, Any]:
    """The actor's view of either critic's parameters: with the privileged critic the
    normaliser holds a dict, and only the actor's key (the contract's 45 numbers) is exported."""
    norm, policy, value = params
    if isinstance(norm.mean, dict):
        k = privileged.ACTOR_KEY
        norm = norm.replace(
            mean=norm.mean[k], summed_variance=norm.summed_variance[k], std=norm.std[k]
        )
    return norm, policy, value


def write_policy(
    out: Path,
    params: tuple[Any, Any, Any],
    cfg: mdp.EnvConfig,
    ppo: PPOConfig,
    provenance: dict[str, Any],
    name: str | None = None,
) -> dict[str, Any]:
    """The policy folder: contract, weights, test vectors, provenance. Returns the contract."""
    robot = load_robot()
    params = actor_params(params)
    out.mkdir(parents=True, exist_ok=True)
    name = name or out.name
    meta = contract(robot, cfg, ppo, name)
    (out / "policy.json").write_text(json.dumps(meta, indent=1) + "\n")
    save_file(tensors(params, robot.nu), str(out / "policy.safetensors"))
    (out / "test_vectors.json").write_text(json.dumps(test_vectors(params, ppo, robot, cfg)) + "\n")
    prov = {
        **provenance,
        "reward_weights": dataclasses.asdict(cfg.rewards),
        "env_config": dataclasses.asdict(cfg),
        "ppo_config": dataclasses.asdict(ppo),
        "mjcf_sha256": robot.mjcf_sha256,
        "exported_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    (out / "provenance.json").write_text(json.dumps(prov, indent=1) + "\n")
    return meta


def random_params(ppo: PPOConfig, seed: int) -> tuple[Any, Any, Any]:
    net = make_networks(ppo, mdp.OBS_SIZE, load_robot().nu)
    k1, k2 = jax.random.split(jax.random.PRNGKey(seed))
    norm = running_statistics.init_state(specs.Array((mdp.OBS_SIZE,), jnp.dtype("float32")))
    # non-trivial statistics so a reader that ignores the normaliser fails the test vectors
    rng = np.random.default_rng(seed)
    norm = norm.replace(
        mean=jnp.asarray(rng.normal(0, 0.3, mdp.OBS_SIZE), jnp.float32),
        std=jnp.asarray(rng.uniform(0.5, 2.0, mdp.OBS_SIZE), jnp.float32),
    )
    return norm, net.policy_network.init(k1), net.value_network.init(k2)


def export_from_run(run: Path, out: Path, name: str | None = None) -> None:
    cfgd = json.loads((run / "config.json").read_text())
    cfg = env_config_from_dict(cfgd["env"])
    ppo = ppo_config_from_dict(cfgd["ppo"])
    ts, meta = load_checkpoint(run / "checkpoint.pkl")
    prov = {
        "source_run": str(run),
        "backend": cfgd["profile"].get("backend"),
        "env_steps": int(ts.env_steps),
        "iterations": int(ts.iteration),
        "num_envs": ppo.num_envs,
        "wall_time_s": float(ts.wall_s),
        "hardware": meta.get("hardware"),
        "git_commit": git_commit(),
        "changes": read_changes(run),
        "trained_on_mjcf_sha256": meta.get("mjcf_sha256"),
    }
    meta_out = write_policy(out, brax_params(ts), cfg, ppo, prov, name)
    # the curves up to this checkpoint (a release folder beside its run keeps no metrics.csv)
    metrics = next(
        (d / "metrics.csv" for d in (run, run.parent) if (d / "metrics.csv").exists()), None
    )
    if metrics is not None:
        # an MJX run's rows are Brax evaluations, fresh episodes each: nothing to skip
        period = meta_out["control_period_s"]
        warmup = (
            0
            if prov["backend"] == "mjx"
            else warmup_iterations(cfg.episode_s, period, ppo.unroll_length)
        )
        plot_curves(
            metrics,
            out / "learning_curves.png",
            warmup,
            prov["changes"],
            float(ts.env_steps),
            ppo.unroll_length,
        )


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--run", type=Path, help="training run folder (config.json + checkpoint.pkl)")
    p.add_argument("--random", action="store_true", help="export a randomly initialised policy")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--name")
    a = p.parse_args(argv)
    if a.random:
        ppo = PPOConfig()
        prov = {
            "source_run": None,
            "backend": None,
            "env_steps": 0,
            "iterations": 0,
            "num_envs": 0,
            "wall_time_s": 0.0,
            "hardware": None,
            "git_commit": git_commit(),
            "note": f"randomly initialised (seed {a.seed}); for integration tests, does not walk",
        }
        write_policy(a.out, random_params(ppo, a.seed), mdp.EnvConfig(), ppo, prov, a.name)
    elif a.run:
        export_from_run(a.run, a.out, a.name)
    else:
        p.error("give --run or --random")
    print(f"exported {a.out}")


if __name__ == "__main__":
    main()
