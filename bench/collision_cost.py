"""What the leg collisions cost the CPU training route (issue 33), side by side in one run.

    python bench/collision_cost.py --policy weights/reemc_walk_v2 --seconds 15 \
        --out bench/results/collision_cost.json

The CPU route's environment (`NativeEnv`: `mujoco.rollout` on 2 threads + the jitted MDP,
1024 envs, v3's training configuration: the box drawn as a mixture, encoder offsets) on
`reemc_feet_only.xml` (v1's and v2's model) and on `reemc.xml` (leg collisions), driven by a
trained policy's actions (walking, so the legs come close as in training; zero actions would
only stand). Alternating blocks A B A B ..., each `--seconds` long, so both models see the same
machine load; the medians are compared. No PPO update: the environment alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import LoadProbe, write_json  # noqa: E402


def make_env(path: Path, num_envs: int) -> Any:
    from reemc_train import mdp
    from reemc_train.backend_native import NativeEnv
    from reemc_train.robot import load_robot

    dr = dataclasses.replace(mdp.BOX_MIXTURE_DR, encoder_offset_rad=0.025)
    # the charge on, so the step's terms count the touching pairs (its value is not used)
    rewards = dataclasses.replace(mdp.WALK_REWARDS, self_contact=-1.0)
    cfg = mdp.EnvConfig(dr=dr, rewards=rewards)
    env = NativeEnv(load_robot(path), cfg, num_envs=num_envs, nthread=2)
    return env


def block(env: Any, policy: Any, obs: Any, seconds: float) -> tuple[float, Any, int]:
    """Step for `seconds`; returns env steps/s, the last observation, contacts seen."""
    import numpy as np

    steps, touched = 0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        act = policy.action(np.asarray(obs))
        obs, out = env.step(act)
        steps += env.n
        touched += int(np.count_nonzero(np.asarray(out.terms["self_contact"])))
    return steps / (time.perf_counter() - t0), obs, touched


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--policy", type=Path, default=Path("weights/reemc_walk_v2"))
    p.add_argument("--seconds", type=float, default=15.0)
    p.add_argument("--blocks", type=int, default=3, help="blocks per model, alternating")
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    import jax.numpy as jnp
    from reemc_train.contract import load_policy
    from sim_bridge.model import FEET_ONLY_PATH, MODEL_PATH

    models = {"feet_only": FEET_ONLY_PATH, "collisions": MODEL_PATH}
    envs, obs = {}, {}
    policy = None
    for name, path in models.items():
        env = make_env(path, a.num_envs)
        if policy is None:
            policy = load_policy(a.policy, list(env.robot.joint_names))
        o = env.reset()
        o, _ = env.step(jnp.zeros((a.num_envs, env.robot.nu), jnp.float32))  # compile
        envs[name], obs[name] = env, o
    probe = LoadProbe()
    rates: dict[str, list[float]] = {n: [] for n in models}
    touched = dict.fromkeys(models, 0)
    for _ in range(a.blocks):
        for name in models:
            r, obs[name], t = block(envs[name], policy, obs[name], a.seconds)
            rates[name].append(r)
            touched[name] += t
    med = {n: statistics.median(v) for n, v in rates.items()}
    res = {
        "policy": str(a.policy),
        "num_envs": a.num_envs,
        "seconds_per_block": a.seconds,
        "steps_per_s": rates,
        "median_steps_per_s": med,
        "collisions_vs_feet_only": med["collisions"] / med["feet_only"],
        "env_periods_with_a_leg_contact": touched,
        "load": probe.finish(),
        "mjx": "not measured: no GPU this session (MJX on CPU says nothing about the GPU route)",
    }
    write_json(a.out, res)
    for n in models:
        print(f"{n}: median {med[n]:.0f} env steps/s over {a.blocks} blocks {rates[n]}")
    print(f"collisions / feet only: {res['collisions_vs_feet_only']:.3f}")


if __name__ == "__main__":
    main()
