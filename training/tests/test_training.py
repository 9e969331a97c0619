"""The CPU training route end to end, and the two physics backends agreeing on one MDP."""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reemc_train import mdp
from reemc_train.robot import Robot
from reemc_train.train import main as train_main

NO_DR = mdp.EnvConfig(dr=mdp.DomainRandomization(enabled=False))


def test_cpu_smoke_training_improves_return_and_resumes(tmp_path: Path) -> None:
    run = tmp_path / "run"
    steps = 64 * 20 * 25
    train_main(
        [
            "--profile",
            "smoke",
            "--run",
            str(run),
            "--steps",
            str(steps),
            "--quiet",
            "--no-dr",
            "--export",
            str(tmp_path / "pol"),
        ]
    )
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    ret = [float(r["reward_per_step"]) for r in rows]
    first, last = np.mean(ret[:5]), np.mean(ret[-5:])
    assert last > first + 0.3, (first, last)
    assert (run / "checkpoint.pkl").is_file() and (run / "curves.png").is_file()
    assert (tmp_path / "pol" / "policy.safetensors").is_file()
    # resume continues from the checkpoint instead of starting over
    train_main(
        ["--profile", "smoke", "--run", str(run), "--steps", str(steps + 64 * 20 * 2), "--quiet"]
    )
    rows2 = list(csv.DictReader(open(run / "metrics.csv")))
    assert len(rows2) == len(rows) + 2
    assert int(rows2[-1]["env_steps"]) == steps + 64 * 20 * 2
    # each process's first iteration is marked: every env was reset there (the curves skip
    # the episode statistics after it), and the export draws the curves up to its checkpoint
    assert [float(r["envs_reset"]) for r in rows2] == [1.0] + [0.0] * (len(rows) - 1) + [1.0, 0.0]
    assert (tmp_path / "pol" / "learning_curves.png").is_file()


def test_curves_skip_the_episode_statistics_after_each_reset() -> None:
    from reemc_train.run_folder import curve_mask, rolling_median, warmup_iterations

    # 20 s episodes at 50 Hz, 20 steps per env per iteration: 50 iterations per episode
    assert warmup_iterations(20.0, 0.02, 20) == 150

    def row(it: int, length: float, reset: str = "") -> dict[str, str]:
        return {"iteration": str(it), "episode_return": str(length * 4), "episode_length":
                str(length), "envs_reset": reset}  # fmt: skip

    rows = [row(i, 800) for i in range(1, 11)]
    rows[3] = row(4, 15)  # an older log's resume: only episodes shorter than one unroll ended
    rows[3]["envs_reset"] = ""
    rows[6]["episode_return"] = "nan"  # an older log's resume: no episode ended at all
    assert curve_mask(rows, 2, unroll_length=20) == [1, 1, 1, 0, 0, 1, 0, 0, 1, 1]
    marked = [row(i, 800, "1.0" if i == 5 else "0.0") for i in range(1, 9)]
    marked[1]["episode_length"] = "10"  # marked rows trust the mark, not the length
    assert curve_mask(marked, 3, unroll_length=20) == [1, 1, 1, 1, 0, 0, 0, 1]
    assert curve_mask(rows, 0, unroll_length=20) == [True] * 10
    med = rolling_median([1.0, float("nan"), 3.0, 100.0, 5.0], window=3)
    assert np.isnan(med[1]) and med[0] == 2.0 and med[2] == 3.0 and med[3] == 5.0


def test_gpu_route_resumes_where_it_stopped(tmp_path: Path, robot: Robot) -> None:
    """The device script's route (Brax PPO on MJX, shrunk) resumed from a checkpoint goes on
    counting from it, in metrics.csv and in the checkpoint's provenance (Brax itself restarts
    from 0). One short run: the checkpoint is a fresh network saved as if 1000 steps (and
    1e5 s) in."""
    from reemc_train.config import PPOConfig
    from reemc_train.networks import make_networks
    from reemc_train.ppo_native import initial_state, make_optimizer
    from reemc_train.run_folder import MetricsLog, load_checkpoint, save_checkpoint

    run = tmp_path / "run"
    cfg = PPOConfig()
    net = make_networks(cfg, mdp.OBS_SIZE, robot.nu)
    ts = initial_state(net, make_optimizer(cfg), mdp.OBS_SIZE, seed=0)
    save_checkpoint(run / "checkpoint.pkl", ts._replace(env_steps=1000, wall_s=1e5), {})
    log = MetricsLog(run / "metrics.csv")
    for step in (500, 1000, 1500):  # 1500: an iteration past the checkpoint, redone now
        log.write({"env_steps": step, "wall_s": step / 200})
    train_main(
        ["--profile", "gpu-tiny", "--run", str(run), "--quiet", "--no-dr", "--steps", "1320"]
    )
    again = load_checkpoint(run / "checkpoint.pkl")[0]
    assert again.env_steps == 1320 and again.wall_s > 1e5, (again.env_steps, again.wall_s)
    steps = [float(r["env_steps"]) for r in csv.DictReader(open(run / "metrics.csv"))]
    assert steps[:2] == [500, 1000] and 1500 not in steps, steps
    assert steps == sorted(steps) and steps[-1] > 1000, steps


def test_native_and_mjx_backends_agree(robot: Robot) -> None:
    """Same initial state, same actions: both backends give the same RobotState, observation and
    reward through the one MDP definition (MJX's contact solver differs slightly from C)."""
    from mujoco import mjx

    from reemc_train.robot_state import StateLayout, robot_consts, robot_state_from_arrays

    lay, rc, m = StateLayout(robot), robot_consts(robot, NO_DR), robot.model
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    mx = mjx.put_model(m)
    dx = mjx.put_data(m, d)
    step_x = jax.jit(
        lambda dx, u: jax.lax.fori_loop(
            0, robot.control_substeps, lambda _, x: mjx.step(mx, x.replace(ctrl=u)), dx
        )
    )
    fsum_c, fsum_x = [], []
    for k in range(10):
        u = robot.default_q + 0.03 * np.sin(0.3 * k + np.arange(12))
        d.ctrl[:] = u
        for _ in range(robot.control_substeps):
            mujoco.mj_step(m, d)
        dx = step_x(dx, jnp.asarray(u, jnp.float32))
        vec_c = np.concatenate([[0.0], d.qpos, d.qvel])
        vec_x = np.concatenate([[0.0], np.asarray(dx.qpos), np.asarray(dx.qvel)])
        rs_c = robot_state_from_arrays(lay, jnp.asarray(vec_c), jnp.asarray(d.sensordata))
        rs_x = robot_state_from_arrays(lay, jnp.asarray(vec_x), dx.sensordata)
        # float32 MJX vs float64 C and different contact solvers: millimetres and milliradians
        assert np.allclose(rs_c.q, rs_x.q, atol=1e-2), k
        assert np.allclose(rs_c.base_pos, rs_x.base_pos, atol=5e-3), k
        # instantaneous contact forces differ per solver; compare their means below
        fsum_c.append(np.asarray(rs_c.foot_force))
        fsum_x.append(np.asarray(rs_x.foot_force))
        assert np.allclose(rs_c.tau, rs_x.tau, rtol=0.1, atol=5.0), k
        assert np.allclose(rs_c.head_pos, rs_x.head_pos, atol=5e-3), k
        ms = mdp.reset_mdp(NO_DR, rc, rs_c, jax.random.PRNGKey(1))
        oc = mdp.observation(NO_DR, rc, rs_c, ms, None)
        ox = mdp.observation(NO_DR, rc, rs_x, ms, None)
        assert np.allclose(oc[:4], ox[:4], atol=2e-2) and np.allclose(oc[7:19], ox[7:19], atol=1e-2)
    fc, fx = np.mean(fsum_c, axis=0), np.mean(fsum_x, axis=0)
    assert abs(fc.sum() - robot.mass * 9.81) < 0.1 * robot.mass * 9.81
    assert np.allclose(fc, fx, rtol=0.15), (fc, fx)


def test_changing_a_run_is_recorded_and_bounded(tmp_path: Path, monkeypatch) -> None:
    import dataclasses
    import json

    import pytest

    from reemc_train.config import PPOConfig, config_dict, env_config_from_dict
    from reemc_train.run_folder import change_run

    cfg = mdp.EnvConfig()
    saved = config_dict(cfg, PPOConfig(num_envs=4), {"backend": "native"})
    (tmp_path / "config.json").write_text(json.dumps(saved))
    monkeypatch.setenv("REEMC_CHANGE_NOTE", "why")
    new = change_run(
        tmp_path, saved, cfg, ["pose=-0.2"], ["tracking_sigma=0.2", "stand_at_zero_command=false"]
    )
    assert new.rewards.pose == -0.2 and new.tracking_sigma == 0.2
    assert new.stand_at_zero_command is False
    # the run's configuration now says so, and the log says when, what and why
    assert env_config_from_dict(json.loads((tmp_path / "config.json").read_text())["env"]) == new
    (entry,) = json.loads((tmp_path / "changes.json").read_text())
    assert entry["reward_weights"] == {"pose": [cfg.rewards.pose, -0.2]}
    assert entry["env"]["tracking_sigma"] == [cfg.tracking_sigma, 0.2]
    assert entry["note"] == "why" and entry["at_env_steps"] == 0
    # what the policy sees cannot change under it; bad values are refused
    with pytest.raises(SystemExit, match="cannot be changed"):
        change_run(tmp_path, saved, cfg, [], ["episode_s=5"])
    with pytest.raises(SystemExit, match="true or false"):
        change_run(tmp_path, saved, cfg, [], ["stand_at_zero_command=maybe"])
    with pytest.raises(SystemExit, match="a probability"):
        change_run(tmp_path, saved, cfg, [], ["cmd_extreme_prob=1.5"])
    with pytest.raises(SystemExit, match="unknown term"):
        change_run(tmp_path, saved, cfg, ["speed=1"], [])
    # ranges and shares, as many numbers as they have; a setting the run does not use is refused
    with pytest.raises(SystemExit, match="does not use"):
        change_run(tmp_path, saved, cfg, [], ["cmd_change_s=1,8"])
    box = dataclasses.replace(cfg, dr=mdp.BOX_MIXTURE_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S)
    changed = change_run(
        tmp_path, saved, box, [], ["cmd_change_s=1,8", "dr.box_mixture=0.35,0.35,0.2,0.1"]
    )
    assert changed.cmd_change_s == (1.0, 8.0)
    assert changed.dr.box_mixture == (0.35, 0.35, 0.2, 0.1)
    assert json.loads((tmp_path / "changes.json").read_text())[-1]["dr"]["box_mixture"] == [
        list(mdp.BOX_MIXTURE_DR.box_mixture),
        [0.35, 0.35, 0.2, 0.1],
    ]
    for bad, msg in (
        ("cmd_change_s=1", "2 comma-separated"),
        ("cmd_change_s=3,1", "0 < lo <= hi"),
        ("dr.box_mixture=0,0,0,0", "not all zero"),
        ("dr.box_mixture=0.5,-0.1,0.3,0.3", "negative"),
    ):
        with pytest.raises(SystemExit, match=msg):
            change_run(tmp_path, saved, box, [], [bad])
    # a configuration written before the standing gate existed trained without it
    legacy = dataclasses.asdict(dataclasses.replace(cfg, cmd_extreme_prob=0.5))
    del legacy["stand_at_zero_command"]
    assert env_config_from_dict(legacy).stand_at_zero_command is False
    # ... and one written before our later additions drew commands uniformly, with no
    # charge on the soles' overlap or on sliding soles
    del legacy["cmd_extreme_prob"], legacy["rewards"]["feet_separation"]
    del legacy["rewards"]["feet_slip"], legacy["rewards"]["stand_drift"]
    del legacy["rewards"]["stand_feet_down"]
    old = env_config_from_dict(legacy)
    assert old.cmd_extreme_prob == 0.0 and old.rewards.feet_separation == 0.0
    assert old.rewards.feet_slip == 0.0 and old.rewards.stand_drift == 0.0
    assert old.rewards.stand_feet_down == 0.0


def test_metrics_log_widens_for_a_new_term(tmp_path: Path) -> None:
    import csv

    from reemc_train.run_folder import MetricsLog

    path = tmp_path / "metrics.csv"
    MetricsLog(path).write({"env_steps": 1.0, "pose": -0.1})
    log = MetricsLog(path)  # a resumed run
    log.write({"env_steps": 2.0, "pose": -0.2, "feet_separation": -0.3})
    log.write({"env_steps": 3.0, "pose": -0.3, "feet_separation": -0.4})
    with open(path) as f:
        rows = list(csv.DictReader(f))
    assert [r["env_steps"] for r in rows] == ["1.0", "2.0", "3.0"]
    assert [r["feet_separation"] for r in rows] == ["", "-0.3", "-0.4"]
    assert [r["pose"] for r in rows] == ["-0.1", "-0.2", "-0.3"]
    # resumed from a checkpoint at 2 steps: the row past it is redone, not duplicated
    MetricsLog(path).drop_after(2)
    with open(path) as f:
        assert [r["env_steps"] for r in csv.DictReader(f)] == ["1.0", "2.0"]


def test_a_fine_tune_keeps_its_source_s_environment(tmp_path: Path, robot: Robot) -> None:
    """`--init-from RUN` alone goes on in the source's environment (its box draw, its command
    schedule), `--set` applies on top in the same command and is logged; a named `--dr` still
    replaces the environment, logged as a change."""
    import dataclasses
    import json

    from reemc_train.config import PPOConfig, config_dict, env_config_from_dict
    from reemc_train.networks import make_networks
    from reemc_train.ppo_native import initial_state, make_optimizer
    from reemc_train.run_folder import MetricsLog, save_checkpoint

    src = tmp_path / "src"
    cfg = PPOConfig(num_envs=64, unroll_length=20, num_minibatches=4, num_updates_per_batch=4)
    env = dataclasses.replace(
        mdp.EnvConfig(), dr=mdp.BOX_MIXTURE_DR, cmd_change_s=mdp.BOX_CMD_CHANGE_S
    )
    ts = initial_state(make_networks(cfg, mdp.OBS_SIZE, robot.nu), make_optimizer(cfg), 45, 0)
    save_checkpoint(src / "checkpoint.pkl", ts._replace(env_steps=1000), {})
    MetricsLog(src / "metrics.csv").write({"env_steps": 1000, "wall_s": 5.0})
    prof = {"backend": "native", "num_envs": 64, "steps": 1000}
    (src / "config.json").write_text(json.dumps(config_dict(env, cfg, prof)))

    def start(name: str, *extra: str) -> tuple[mdp.EnvConfig, list]:
        run = tmp_path / name
        args = ["--profile", "smoke", "--run", str(run), "--init-from", str(src)]
        train_main([*args, "--steps", "0", "--quiet", *extra])
        saved = json.loads((run / "config.json").read_text())
        return env_config_from_dict(saved["env"]), json.loads((run / "changes.json").read_text())

    kept, log = start("kept", "--set", "cmd_change_s=1,8")
    assert kept == dataclasses.replace(env, cmd_change_s=(1.0, 8.0))
    assert log[0]["init_from"] == str(src) and log[0]["env"] == {} and log[0]["dr"] == {}
    assert log[1]["env"] == {"cmd_change_s": [[1.0, 3.0], [1.0, 8.0]]}
    named, log = start("named", "--dr", "v1")
    assert named.dr == mdp.DomainRandomization() and named.cmd_change_s is None
    assert log[0]["dr"]["box_draw"] == ["mixture", "independent"], log[0]["dr"]


def test_the_mirror_loss_is_logged_and_its_weight_is_a_recorded_change(
    tmp_path: Path, monkeypatch
) -> None:
    import json

    import pytest

    run = tmp_path / "run"
    base = ["--profile", "smoke", "--run", str(run), "--quiet", "--no-dr"]
    train_main([*base, "--steps", str(64 * 20 * 2)])
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    # logged without being charged: how asymmetric a policy is, for every run
    assert all(float(r["loss/symmetry_loss"]) > 0.0 for r in rows)
    monkeypatch.setenv("REEMC_CHANGE_NOTE", "mirror")
    train_main([*base, "--steps", str(64 * 20 * 4), "--symmetry", "2"])
    cfg = json.loads((run / "config.json").read_text())["ppo"]
    assert cfg["symmetry_coef"] == 2.0
    entry = json.loads((run / "changes.json").read_text())[-1]
    assert entry["ppo"] == {"symmetry_coef": [0.0, 2.0]} and entry["note"] == "mirror"
    assert entry["at_env_steps"] == 64 * 20 * 2
    rows = list(csv.DictReader(open(run / "metrics.csv")))
    assert len(rows) == 4
    with pytest.raises(SystemExit, match=">= 0"):
        train_main([*base, "--steps", str(64 * 20 * 4), "--symmetry", "-1"])


def test_a_resumed_run_takes_a_new_learning_rate_as_a_recorded_change(
    tmp_path: Path, monkeypatch
) -> None:
    import json

    import pytest

    from reemc_train.config import ppo_config_from_dict
    from reemc_train.ppo_native import make_optimizer

    run = tmp_path / "run"
    base = ["--profile", "smoke", "--run", str(run), "--quiet", "--no-dr"]
    train_main([*base, "--steps", str(64 * 20 * 2)])
    monkeypatch.setenv("REEMC_CHANGE_NOTE", "anneal")
    train_main([*base, "--steps", str(64 * 20 * 3), "--learning-rate", "1e-4"])
    cfg = json.loads((run / "config.json").read_text())["ppo"]
    assert cfg["learning_rate"] == 1e-4
    entry = json.loads((run / "changes.json").read_text())[-1]
    assert entry["ppo"] == {"learning_rate": [3e-4, 1e-4]} and entry["note"] == "anneal"
    assert entry["at_env_steps"] == 64 * 20 * 2
    assert len(list(csv.DictReader(open(run / "metrics.csv")))) == 3
    # the optimizer the resumed run builds steps at the new size (Adam's first step: lr·sign)
    params = {"w": jnp.ones(3)}
    opt = make_optimizer(ppo_config_from_dict(cfg))
    upd, _ = opt.update({"w": jnp.full(3, 0.01)}, opt.init(params), params)
    assert jnp.allclose(upd["w"], -1e-4, rtol=1e-3), upd
    for bad in ("0", "-1e-4", "nan"):
        with pytest.raises(SystemExit, match="step size > 0"):
            train_main([*base, "--steps", str(64 * 20 * 3), f"--learning-rate={bad}"])
