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
import dataclasses
import json
import math
import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from reemc_train import mdp, widen
from reemc_train.backend_native import NativeEnv
from reemc_train.config import (
    PROFILES,
    SETTABLE_DR,
    SETTABLE_ENV,
    PPOConfig,
    config_dict,
    env_config_from_dict,
    ppo_config_from_dict,
)
from reemc_train.curriculum import Curriculum
from reemc_train.export import export_from_run
from reemc_train.ppo_native import train
from reemc_train.robot import load_robot
from reemc_train.run_folder import (
    MetricsLog,
    TrainState,
    change_run,
    hardware,
    init_from,
    load_checkpoint,
    log_ppo_change,
    plot_curves,
    read_changes,
    save_checkpoint,
    warmup_iterations,
)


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
        critic_obs=ppo_cfg.critic == "privileged",
    )
    adr_file = run / "adr.json"
    if env.adr is not None and adr_file.exists():  # the curriculum goes on where it stood
        env.adr = Curriculum.load(adr_file)
        env.redraw_variants()
        print(f"curriculum resumed from {adr_file}: {env.adr.moves} moves so far")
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

    warmup = warmup_iterations(env_cfg.episode_s, robot.control_period_s, ppo_cfg.unroll_length)

    def curves() -> None:
        plot_curves(
            run / "metrics.csv",
            run / "curves.png",
            warmup,
            read_changes(run),
            unroll_length=ppo_cfg.unroll_length,
        )

    first = [True]  # this process's first iteration follows a reset of every env

    def on_iter(ts: TrainState, m: dict[str, float]) -> None:
        log.write({**m, "envs_reset": float(first[0])})
        first[0] = False
        bar.update(int(ts.env_steps - bar.n))
        bar.set_postfix(
            ret=f"{m['episode_return']:.1f}",
            len=f"{m['episode_length']:.0f}",
            sps=f"{m['sps']:.0f}",
        )
        if ts.iteration % checkpoint_every == 0 or ts.env_steps >= steps:
            save_checkpoint(ckpt, ts, meta)
            if env.adr is not None:
                env.adr.save(adr_file)
            curves()

    ts = train(
        env, ppo_cfg, steps, seed=seed, resume=resume, on_iteration=on_iter, deadline=deadline
    )
    save_checkpoint(ckpt, ts, meta)
    if env.adr is not None:
        env.adr.save(adr_file)
    curves()
    bar.close()
    return ts


def new_env_config(dr_name: str, clock: str, rewards: str, no_dr: bool) -> mdp.EnvConfig:
    """A new run's environment from the command line's names."""
    dr = {"box": mdp.BOX_DR, "box-mixture": mdp.BOX_MIXTURE_DR, "box-adr": mdp.BOX_ADR_DR}.get(
        dr_name, mdp.DomainRandomization()
    )
    return mdp.EnvConfig(
        clock=mdp.WALK_CLOCK if clock == "walk" else mdp.PAPER_CLOCK,
        rewards=mdp.WALK_REWARDS if rewards == "walk" else mdp.PAPER_REWARDS,
        dr=dataclasses.replace(dr, enabled=not no_dr),
        stand_at_zero_command=rewards == "walk",
        cmd_extreme_prob=mdp.WALK_CMD_EXTREME_PROB if rewards == "walk" else 0.0,
        cmd_change_s=mdp.BOX_CMD_CHANGE_S if dr_name.startswith("box") else None,
    )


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
        help="gait timing: walk (0.1/0.4 s, default) or the paper's 0.35/0.75 s",
    )
    p.add_argument(
        "--rewards",
        choices=["walk", "paper"],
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
        help=f"change a reward-shaping setting of a run, resumed or new (logged in changes.json): "
        f"{', '.join(SETTABLE_ENV)}; or how its box is drawn: "
        f"{', '.join('dr.' + k for k in SETTABLE_DR)} (a range or shares comma-separated: "
        "cmd_change_s=1,8, dr.box_mixture=0.35,0.35,0.2,0.1)",
    )
    p.add_argument("--no-dr", action="store_true", help="train without domain randomisation")
    p.add_argument(
        "--dr",
        choices=["v1", "box", "box-mixture", "box-adr"],
        help="a new run's randomisation: v1 (reemc_walk_v1's narrow ranges, default) or box "
        "(the whole robustness box of sim_bridge/box.py, commands changing every 1-3 s) or "
        "box-mixture (the box drawn as it is asked: nominal, one axis far, half corners; "
        "joint damping, armature and friction loss randomised too) or box-adr (the same, each "
        "axis's reach set by an automatic curriculum, adr.json; native backend only)",
    )
    p.add_argument(
        "--init-from",
        type=Path,
        metavar="RUN",
        help="a new run starts from this run's checkpoint (fine-tuning; its metrics and "
        "changes come along). It keeps the source's environment unless --dr, --no-dr, --clock "
        "or --rewards say otherwise; --set and --set-reward apply on top; every difference "
        "is logged in changes.json",
    )
    p.add_argument(
        "--critic",
        choices=["actor", "privileged"],
        help="a new run's value-network input: the actor's observation (default) or privileged "
        "state (asymmetric actor-critic; with --init-from, the actor is kept and a new value "
        "network starts)",
    )
    p.add_argument(
        "--critic-warmup-steps",
        type=float,
        default=0.0,
        help="with --critic privileged: env steps the actor stays frozen while the new critic "
        "learns",
    )
    p.add_argument(
        "--symmetry",
        type=float,
        metavar="COEF",
        help="weight of the mirror loss (reemc_train/symmetry.py: the policy's mean at the "
        "left-right mirrored observation should be the mirror of its mean), for a new or "
        "resumed run; logged in changes.json; both routes (on MJX it is added to Brax's PPO "
        "loss)",
    )
    p.add_argument(
        "--learning-rate",
        type=float,
        metavar="LR",
        help="Adam's step size, for a new or resumed run (a trained policy's late fine-tune "
        "may want a smaller one; Adam's moments carry over); logged in changes.json",
    )
    p.add_argument(
        "--actor-hidden",
        metavar="N,N,...",
        help="the actor's hidden sizes: a new run's, or a resumed run's actor widened to them "
        "(reemc_train/widen.py: the same policy at the first step, new units learning from "
        "there; same depth, no layer narrower); logged in changes.json",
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
        named = a.dr is not None or a.no_dr or a.clock is not None or a.rewards is not None
        if a.init_from and not named:
            # a fine-tune goes on in its source's environment unless told otherwise
            src = json.loads((a.init_from / "config.json").read_text())
            env_cfg = env_config_from_dict(src["env"])
        else:
            env_cfg = new_env_config(a.dr or "v1", a.clock or "walk", a.rewards or "walk", a.no_dr)
        ppo_cfg = PPOConfig(
            num_envs=prof["num_envs"],
            unroll_length=prof["unroll_length"],
            num_minibatches=prof["num_minibatches"],
            num_updates_per_batch=prof["num_updates_per_batch"],
        )
        carried = run / "checkpoint.pkl"
        if carried.exists() and not a.init_from:
            # a checkpoint carried without its config (the device script's RESUME): the networks
            # are the ones its parameters say, not the profile's default sizes
            params = load_checkpoint(carried)[0].params
            ppo_cfg = dataclasses.replace(
                ppo_cfg,
                policy_hidden=widen.layer_sizes(params.policy),
                value_hidden=widen.layer_sizes(params.value),
            )
        if a.init_from:
            ppo_cfg = init_from(run, a.init_from, env_cfg)
        if a.critic:
            start = int(load_checkpoint(run / "checkpoint.pkl")[0].env_steps) if a.init_from else 0
            warm = int(a.critic_warmup_steps)
            old_ppo = ppo_cfg
            ppo_cfg = dataclasses.replace(
                ppo_cfg, critic=a.critic, policy_frozen_until=start + warm if warm else 0
            )
            if a.init_from:
                log_ppo_change(run, start, old_ppo, ppo_cfg)
        saved = config_dict(env_cfg, ppo_cfg, prof)
        cfg_file.write_text(json.dumps(saved, indent=1))
        if a.set_reward or a.set:  # on top of the source's (or the named) environment
            env_cfg = change_run(run, saved, env_cfg, a.set_reward, a.set)

    learner: dict[str, Any] = {}
    if a.symmetry is not None:
        if a.symmetry < 0.0:
            raise SystemExit(f"--symmetry: a weight >= 0, got {a.symmetry}")
        learner["symmetry_coef"] = a.symmetry
    if a.learning_rate is not None:
        if not (math.isfinite(a.learning_rate) and a.learning_rate > 0.0):
            raise SystemExit(f"--learning-rate: a finite step size > 0, got {a.learning_rate}")
        learner["learning_rate"] = a.learning_rate
    if a.actor_hidden is not None:
        resumed = (run / "checkpoint.pkl").exists()
        if resumed and prof["backend"] != "native":
            raise SystemExit("--actor-hidden: widening a trained actor is the native trainer's")
        learner["policy_hidden"] = parse_hidden(a.actor_hidden, ppo_cfg.policy_hidden, resumed)
    changed = dataclasses.replace(ppo_cfg, **learner)
    if changed != ppo_cfg:
        ckpt = run / "checkpoint.pkl"
        at = int(load_checkpoint(ckpt)[0].env_steps) if ckpt.exists() else 0
        log_ppo_change(run, at, ppo_cfg, changed)
        ppo_cfg = changed
        saved = {**saved, "ppo": dataclasses.asdict(ppo_cfg)}
        cfg_file.write_text(json.dumps(saved, indent=1))
    deadline = time.time() + 60 * a.minutes if a.minutes else None
    t0 = time.time()
    if prof["backend"] != "native" and env_cfg.dr.enabled and env_cfg.dr.box_draw == "adr":
        raise SystemExit(
            "--dr box-adr: the curriculum redraws variants between iterations, which Brax's "
            "trainer (the MJX route) does not; use box-mixture there"
        )
    if prof["backend"] == "native":
        run_native(run, env_cfg, ppo_cfg, steps, a.seed, a.checkpoint_every, a.quiet, deadline)
    else:
        # MJX and Brax's own trainer only for the GPU route: a CPU run never loads them
        from reemc_train.backend_mjx import train_mjx

        train_mjx(run, env_cfg, ppo_cfg, steps, a.seed, prof, deadline)
    print(f"training done in {time.time() - t0:.0f} s")
    if a.export:
        export_from_run(run, a.export)


def parse_hidden(text: str, current: tuple[int, ...], trained: bool) -> tuple[int, ...]:
    """Layer sizes from `N,N,...`; a `trained` actor only grows, at its depth (`widen`)."""
    try:
        sizes = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise SystemExit(f"--actor-hidden: comma-separated layer sizes, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise SystemExit(f"--actor-hidden: positive layer sizes, got {text!r}")
    why = widen.refusal(current, sizes) if trained else None
    if why is not None:
        raise SystemExit(f"--actor-hidden: {why}")
    return sizes


if __name__ == "__main__":
    main()
