"""Train the REEM-C walking policy.

    reemc-train --profile cpu   --run training/runs/reemc_walk_v1 --steps 60e6   # 2-core CPU
    reemc-train --profile gpu   --run out/gpu_run                                 # one GPU (MJX)
    reemc-train --profile smoke --run /tmp/smoke                                  # CI-sized

The run folder holds config.json, metrics.csv (one row per PPO iteration, every reward term),
checkpoint.pkl (resumed automatically when present) and curves.png. `--export DIR` writes the
policy contract at the end.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

from reemc_train import mdp
from reemc_train.ppo_native import PPOConfig, TrainState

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


def git_commit() -> str:
    try:
        return subprocess.check_output(
            ["git", "rev-parse", "HEAD"], cwd=Path(__file__).parent, text=True
        ).strip()
    except Exception:
        return "unknown"


def hardware() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


class MetricsLog:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.fields: list[str] | None = None
        if path.exists():
            with open(path) as f:
                self.fields = next(csv.reader(f), None)

    def _rows(self) -> list[dict[str, str]]:
        with open(self.path, newline="") as f:
            return list(csv.DictReader(f))

    def _rewrite(self, rows: list[dict[str, str]]) -> None:
        assert self.fields is not None
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields)
            w.writeheader()
            w.writerows(rows)

    def drop_after(self, env_steps: int) -> None:
        """Forget the rows of iterations past `env_steps` (a run killed between checkpoints)."""
        if self.fields is None:
            return
        rows = self._rows()
        keep = [r for r in rows if float(r["env_steps"]) <= env_steps]
        if len(keep) < len(rows):
            self._rewrite(keep)

    def write(self, row: dict[str, float]) -> None:
        new = self.fields is None
        if new:
            self.fields = list(row)
        elif added := [k for k in row if k not in self.fields]:
            # a term added to a resumed run: widen the header, earlier rows leave it blank
            rows = self._rows()
            self.fields = [*self.fields, *added]
            self._rewrite(rows)
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.fields, extrasaction="ignore")
            if new:
                w.writeheader()
            w.writerow(row)


def plot_curves(metrics_csv: Path, out_png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(metrics_csv) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return
    x = [float(r["env_steps"]) / 1e6 for r in rows]

    def col(k: str) -> list[float]:
        return [float(r[k]) if r.get(k) not in (None, "") else math.nan for r in rows]

    fig, ax = plt.subplots(2, 2, figsize=(13, 8))
    ax[0, 0].plot(x, col("episode_return"))
    ax[0, 0].set_title("episode return")
    ax[0, 1].plot(x, col("episode_length"))
    ax[0, 1].set_title("episode length (control steps)")
    ax[1, 0].plot(x, col("fall_share"))
    ax[1, 0].set_title("share of episode ends that are falls")
    for n in mdp.REWARD_NAMES:
        ax[1, 1].plot(x, col(f"reward/{n}"), label=n)
    ax[1, 1].set_title("reward terms (weighted, mean per step)")
    ax[1, 1].legend(fontsize=6, ncol=2)
    for a in ax.flat:
        a.set_xlabel("env steps (M)")
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)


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
)


def _parse_value(what: str, text: str, current: Any) -> Any:
    """`text` as the type of `current`; `what` names the option and key in errors."""
    if isinstance(current, bool):
        if text.lower() not in ("true", "false", "1", "0"):
            raise SystemExit(f"{what}: expected true or false, got {text!r}")
        return text.lower() in ("true", "1")
    try:
        return float(text)
    except ValueError:
        raise SystemExit(f"{what}: expected a number, got {text!r}") from None


def change_run(
    run: Path,
    saved: dict[str, Any],
    env_cfg: mdp.EnvConfig,
    reward_changes: list[str],
    env_changes: list[str],
) -> mdp.EnvConfig:
    """Change reward weights or reward-shaping settings of a run in progress, recording when and
    why in changes.json (REEMC_CHANGE_NOTE gives the why)."""
    from reemc_train.ppo_native import load_checkpoint

    steps = 0
    if (run / "checkpoint.pkl").exists():
        steps = int(load_checkpoint(run / "checkpoint.pkl")[0].env_steps)
    weights: dict[str, float] = {}
    for c in reward_changes:
        k, v = c.split("=", 1)
        if k not in mdp.REWARD_NAMES:
            raise SystemExit(
                f"--set-reward: unknown term {k!r}; terms: {', '.join(mdp.REWARD_NAMES)}"
            )
        weights[k] = _parse_value(f"--set-reward {k}", v, getattr(env_cfg.rewards, k))
    settings: dict[str, Any] = {}
    for c in env_changes:
        k, v = c.split("=", 1)
        if k not in SETTABLE_ENV:
            raise SystemExit(f"--set: {k!r} cannot be changed in a run; these can: {SETTABLE_ENV}")
        settings[k] = _parse_value(f"--set {k}", v, getattr(env_cfg, k))
        if k.endswith("_prob") and not 0.0 <= settings[k] <= 1.0:
            raise SystemExit(f"--set {k}: a probability, in [0, 1]; got {settings[k]}")
    entry: dict[str, Any] = {
        "at_env_steps": steps,
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if weights:
        entry["reward_weights"] = {k: [getattr(env_cfg.rewards, k), v] for k, v in weights.items()}
    if settings:
        entry["env"] = {k: [getattr(env_cfg, k), v] for k, v in settings.items()}
    entry["note"] = os.environ.get("REEMC_CHANGE_NOTE", "")
    env_cfg = dataclasses.replace(
        env_cfg, rewards=dataclasses.replace(env_cfg.rewards, **weights), **settings
    )
    saved["env"] = dataclasses.asdict(env_cfg)
    (run / "config.json").write_text(json.dumps(saved, indent=1))
    log_file = run / "changes.json"
    log = json.loads(log_file.read_text()) if log_file.exists() else []
    log.append(entry)
    log_file.write_text(json.dumps(log, indent=1) + "\n")
    print(f"run changed at {steps:,} steps: {weights} {settings}")
    return env_cfg


def init_from(run: Path, source: Path, env_cfg: mdp.EnvConfig) -> PPOConfig:
    """Start `run` from `source`'s checkpoint: copy it with its metrics and changes, and log
    the new environment configuration as a change at the checkpoint's steps. The networks and
    PPO settings are the source's (they must match its parameters)."""
    import shutil

    from reemc_train.ppo_native import load_checkpoint

    ckpt = source / "checkpoint.pkl"
    if not ckpt.exists():
        raise SystemExit(f"--init-from {source}: no checkpoint.pkl there")
    src_cfg = json.loads((source / "config.json").read_text())
    old_env = env_config_from_dict(src_cfg["env"])
    shutil.copy2(ckpt, run / "checkpoint.pkl")
    for name in ("metrics.csv", "changes.json"):
        if (source / name).exists():
            shutil.copy2(source / name, run / name)
    steps = int(load_checkpoint(ckpt)[0].env_steps)
    old, new = dataclasses.asdict(old_env), dataclasses.asdict(env_cfg)
    diff = {k: [old[k], new[k]] for k in new if old.get(k) != new[k] and k != "dr"}
    dr_diff = {k: [old["dr"].get(k), v] for k, v in new["dr"].items() if old["dr"].get(k) != v}
    log_file = run / "changes.json"
    log = json.loads(log_file.read_text()) if log_file.exists() else []
    log.append(
        {
            "at_env_steps": steps,
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "init_from": str(source),
            "env": diff,
            "dr": dr_diff,
            "note": os.environ.get("REEMC_CHANGE_NOTE", ""),
        }
    )
    log_file.write_text(json.dumps(log, indent=1) + "\n")
    print(f"run starts from {ckpt} at {steps:,} steps; changed: {sorted(diff) + sorted(dr_diff)}")
    return ppo_config_from_dict(src_cfg["ppo"])


def run_native(
    run: Path,
    env_cfg: mdp.EnvConfig,
    ppo_cfg: PPOConfig,
    steps: int,
    seed: int,
    checkpoint_every: int,
    quiet: bool,
    deadline: float | None,
) -> TrainState:
    from tqdm import tqdm

    from reemc_train.backend_native import NativeEnv
    from reemc_train.ppo_native import load_checkpoint, save_checkpoint, train
    from reemc_train.robot import load_robot

    robot = load_robot()
    ckpt = run / "checkpoint.pkl"
    resume = None
    if ckpt.exists():
        resume, _ = load_checkpoint(ckpt)
        print(f"resuming {ckpt}: {resume.env_steps:,} steps, iteration {resume.iteration}")
    env = NativeEnv(
        robot,
        env_cfg,
        ppo_cfg.num_envs,
        seed=seed + (resume.iteration if resume else 0),
        nthread=ppo_cfg.nthread,
    )
    log = MetricsLog(run / "metrics.csv")
    # rows logged after the checkpoint we resume from belong to iterations that will be redone
    log.drop_after(resume.env_steps if resume else 0)
    meta = {
        "config": config_dict(env_cfg, ppo_cfg, {"backend": "native"}),
        "hardware": hardware(),
        "mjcf_sha256": robot.mjcf_sha256,
    }
    bar = tqdm(
        total=steps,
        initial=resume.env_steps if resume else 0,
        unit="step",
        unit_scale=True,
        disable=quiet,
        smoothing=0.1,
    )

    def on_iter(ts: TrainState, m: dict[str, float]) -> None:
        log.write(m)
        bar.update(int(ts.env_steps - bar.n))
        bar.set_postfix(
            ret=f"{m['episode_return']:.1f}",
            len=f"{m['episode_length']:.0f}",
            sps=f"{m['sps']:.0f}",
        )
        if ts.iteration % checkpoint_every == 0 or ts.env_steps >= steps:
            save_checkpoint(ckpt, ts, meta)
            plot_curves(run / "metrics.csv", run / "curves.png")

    ts = train(
        env, ppo_cfg, steps, seed=seed, resume=resume, on_iteration=on_iter, deadline=deadline
    )
    save_checkpoint(ckpt, ts, meta)
    plot_curves(run / "metrics.csv", run / "curves.png")
    bar.close()
    return ts


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--profile", choices=sorted(PROFILES), default="cpu")
    p.add_argument(
        "--run", type=Path, required=True, help="run folder (resumed if it has a checkpoint)"
    )
    p.add_argument("--steps", type=float, help="total env steps (default: the profile's)")
    p.add_argument("--num-envs", type=int)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--clock",
        choices=["walk", "paper"],
        default="walk",
        help="gait timing: walk (0.1/0.4 s, default) or the paper's 0.35/0.75 s",
    )
    p.add_argument(
        "--rewards",
        choices=["walk", "paper"],
        default="walk",
        help="reward weights: walk (stronger clock terms, both feet down at a zero command, a "
        "charge on the soles' overlap, commands at the range's ends more often; default) or "
        "the paper's",
    )
    p.add_argument(
        "--set-reward",
        action="append",
        default=[],
        metavar="TERM=WEIGHT",
        help="change a reward weight of an existing run (recorded in changes.json)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=f"change a reward-shaping setting of an existing run (recorded in changes.json): "
        f"{', '.join(SETTABLE_ENV)}",
    )
    p.add_argument("--no-dr", action="store_true", help="train without domain randomisation")
    p.add_argument(
        "--dr",
        choices=["v1", "box"],
        default="v1",
        help="a new run's randomisation: v1 (reemc_walk_v1's narrow ranges, default) or box "
        "(the whole robustness box of sim_bridge/box.py, commands changing every 1-3 s)",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        metavar="RUN",
        help="a new run starts from this run's checkpoint (fine-tuning; its metrics and "
        "changes come along, the new configuration is logged in changes.json)",
    )
    p.add_argument("--checkpoint-every", type=int, default=10, help="iterations")
    p.add_argument("--minutes", type=float, help="stop (and checkpoint) after this wall time")
    p.add_argument("--export", type=Path, help="export the policy contract here at the end")
    p.add_argument("--quiet", action="store_true")
    a = p.parse_args(argv)

    prof = dict(PROFILES[a.profile])
    if a.num_envs:
        prof["num_envs"] = a.num_envs
    steps = int(a.steps if a.steps is not None else prof["steps"])
    run: Path = a.run
    run.mkdir(parents=True, exist_ok=True)
    cfg_file = run / "config.json"
    if cfg_file.exists():  # a resumed run keeps its own configuration
        saved = json.loads(cfg_file.read_text())
        env_cfg = env_config_from_dict(saved["env"])
        ppo_cfg = ppo_config_from_dict(saved["ppo"])
        prof = saved["profile"]
        if a.set_reward or a.set:
            env_cfg = change_run(run, saved, env_cfg, a.set_reward, a.set)
    else:
        dr = mdp.BOX_DR if a.dr == "box" else mdp.DomainRandomization()
        env_cfg = mdp.EnvConfig(
            clock=mdp.WALK_CLOCK if a.clock == "walk" else mdp.PAPER_CLOCK,
            rewards=mdp.WALK_REWARDS if a.rewards == "walk" else mdp.PAPER_REWARDS,
            dr=dataclasses.replace(dr, enabled=not a.no_dr),
            stand_at_zero_command=a.rewards == "walk",
            cmd_extreme_prob=mdp.WALK_CMD_EXTREME_PROB if a.rewards == "walk" else 0.0,
            cmd_change_s=mdp.BOX_CMD_CHANGE_S if a.dr == "box" else None,
        )
        ppo_cfg = PPOConfig(
            num_envs=prof["num_envs"],
            unroll_length=prof["unroll_length"],
            num_minibatches=prof["num_minibatches"],
            num_updates_per_batch=prof["num_updates_per_batch"],
        )
        if a.init_from:
            ppo_cfg = init_from(run, a.init_from, env_cfg)
        cfg_file.write_text(json.dumps(config_dict(env_cfg, ppo_cfg, prof), indent=1))

    deadline = time.time() + 60 * a.minutes if a.minutes else None
    t0 = time.time()
    if prof["backend"] == "native":
        run_native(run, env_cfg, ppo_cfg, steps, a.seed, a.checkpoint_every, a.quiet, deadline)
    else:
        from reemc_train.backend_mjx import train_mjx

        train_mjx(run, env_cfg, ppo_cfg, steps, a.seed, prof, deadline)
    print(f"training done in {time.time() - t0:.0f} s")
    if a.export:
        from reemc_train.export import export_from_run

        export_from_run(run, a.export)


if __name__ == "__main__":
    main()
