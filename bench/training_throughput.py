"""Training throughput on this machine: the live run's own log, and a short dedicated measurement.

    python bench/training_throughput.py --run training/runs/reemc_walk_v1 --seconds 20 \
        --out bench/results/training.json

1. `<run>/metrics.csv` (written by reemc_train.train every PPO iteration): env steps/s overall
   (env_steps / wall_s of the last row) and the median `sps` of the last 20 iterations, plus the
   split between environment stepping (t_env_s) and the PPO update (t_update_s).
2. The CPU route's environment alone (reemc_train.backend_native.NativeEnv, `mujoco.rollout` on
   2 threads + the jitted MDP, 1024 envs like `--profile cpu`) stepped with zero actions for
   `--seconds`: env steps/s without the PPO update. It shares the 2 cores with any live run, so
   on a busy machine it is a lower bound (the load is recorded).
The paper's figure: 200M steps in 56 min on one RTX 4090 = 59.5k steps/s.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import LoadProbe, write_json  # noqa: E402

PAPER_STEPS = 200e6
PAPER_SECONDS = 56 * 60


def from_metrics(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {"available": False, "path": str(path)}
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return {"available": False, "path": str(path)}
    last = rows[-1]
    tail = rows[-20:]
    sps = sorted(float(r["sps"]) for r in tail)
    t_env = sum(float(r["t_env_s"]) for r in tail)
    t_upd = sum(float(r["t_update_s"]) for r in tail)
    return {
        "available": True,
        "path": str(path),
        "iterations": len(rows),
        "env_steps": int(float(last["env_steps"])),
        "wall_s": float(last["wall_s"]),
        "overall_steps_per_s": float(last["env_steps"]) / float(last["wall_s"]),
        "median_sps_last20": sps[len(sps) // 2],
        "env_share_last20": t_env / (t_env + t_upd) if t_env + t_upd > 0 else None,
        "mtime_age_s": time.time() - path.stat().st_mtime,
    }


def dedicated(seconds: float, num_envs: int) -> dict[str, Any]:
    import jax.numpy as jnp
    from reemc_train import mdp
    from reemc_train.backend_native import NativeEnv
    from reemc_train.robot import load_robot

    t0 = time.perf_counter()
    env = NativeEnv(load_robot(), mdp.EnvConfig(), num_envs=num_envs, nthread=2)
    env.reset()
    act = jnp.zeros((num_envs, env.robot.nu), jnp.float32)
    env.step(act)  # compile
    setup = time.perf_counter() - t0
    probe = LoadProbe()
    steps = 0
    c1 = time.process_time()
    t1 = time.perf_counter()
    while time.perf_counter() - t1 < seconds:
        env.step(act)
        steps += num_envs
    dt = time.perf_counter() - t1
    cpu = time.process_time() - c1
    return {
        "cpu_s": cpu,
        "env_steps_per_cpu_s": steps / cpu if cpu > 0 else None,
        "num_envs": num_envs,
        "nthread": 2,
        "seconds": dt,
        "env_steps": steps,
        "env_steps_per_s": steps / dt,
        "setup_and_compile_s": setup,
        "load": probe.finish(),
    }


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--run", type=Path, default=Path("training/runs/reemc_walk_v1"))
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--out", type=Path, required=True)
    a = p.parse_args()
    res: dict[str, Any] = {
        "paper_rtx4090_steps_per_s": PAPER_STEPS / PAPER_SECONDS,
        "live_run": from_metrics(a.run / "metrics.csv"),
        "gpu": "no GPU in this run (none on this machine)",
    }
    if a.seconds > 0:
        res["native_env_only"] = dedicated(a.seconds, a.num_envs)
    write_json(a.out, res)
    lr = res["live_run"]
    if lr.get("available"):
        print(
            f"live run: {lr['overall_steps_per_s']:.0f} steps/s overall, "
            f"median sps (last 20) {lr['median_sps_last20']:.0f}"
        )
    if "native_env_only" in res:
        print(f"NativeEnv alone: {res['native_env_only']['env_steps_per_s']:.0f} steps/s")


if __name__ == "__main__":
    main()
