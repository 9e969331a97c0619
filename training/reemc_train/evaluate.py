"""Evaluate an exported policy in plain MuJoCo (not MJX), from the exported files and the MJCF.

    reemc-eval weights/reemc_walk_v1                  # full report into weights/reemc_walk_v1/eval/
    reemc-eval weights/reemc_walk_v1 --quick          # a few commands, no pictures

The policy runs through `contract.Policy` (numpy, from policy.safetensors) — not through Brax —
and the observation through the MDP definition training used, built from the exported
provenance. Reports per command the mean tracking errors, falls (and which termination fired),
the share of time each foot's contact follows the clock, stance-foot slip and base height; a
standing-drift test; a lateral push test; all with domain randomisation off and then on; and
writes report.json, plots and a filmstrip.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # offscreen rendering; must precede importing mujoco
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from sim_bridge.model import STAND_KEY

from reemc_train import actuation, mdp
from reemc_train.contract import Policy, load_policy
from reemc_train.robot import load_robot
from reemc_train.robot_state import StateLayout, robot_consts, robot_state_from_arrays

GRID_VX = (-0.3, 0.0, 0.5, 1.0)
GRID_VY = (-0.3, 0.0, 0.3)
GRID_YAW = (-0.5, 0.0, 0.5)
CMD = mdp.OBS_SLICES["command"]
SETTLE_S = 2.0  # `err_*` leave out the first 2 s (start from standing); `err_*_full` do not
PUSH_N, PUSH_S = 50.0, 0.2
# gait thresholds (issue 3 names the criteria, not the numbers): contact must follow the clock well
# above the 60 % a foot that never lifts scores against a 0.4 s swing in a 1.0 s cycle
GAIT_MATCH_MIN = 0.75
SLIP_MEAN_MAX, SLIP_WORST_MAX = 0.10, 0.20  # m/s, stance-foot horizontal speed
BASE_HEIGHT_BAND = (0.75, 0.85)  # m, "near 0.8 m"


@dataclass
class Push:
    """A force on the base's centre of mass, `force_xy` in the heading frame the base has when
    the push begins (so "lateral" stays lateral whatever the heading drifted to)."""

    start_s: float
    duration_s: float
    force_xy: tuple[float, float]


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    cmd: list[list[float]] = field(default_factory=list)
    vel: list[list[float]] = field(default_factory=list)  # heading-frame vx, vy, world yaw rate
    base: list[list[float]] = field(default_factory=list)
    contact: list[list[bool]] = field(default_factory=list)
    stance: list[list[bool]] = field(default_factory=list)
    foot_speed: list[list[float]] = field(default_factory=list)  # sole site, horizontal
    contact_slip: list[list[float]] = field(default_factory=list)  # at the contact points
    fell: bool = False
    fall_time: float | None = None
    fall_reasons: list[str] = field(default_factory=list)


def env_config_of(policy_dir: Path) -> mdp.EnvConfig:
    from reemc_train.train import env_config_from_dict

    prov = json.loads((policy_dir / "provenance.json").read_text())
    return env_config_from_dict(prov["env_config"])


class Evaluator:
    def __init__(self, policy_dir: Path) -> None:
        self.robot = load_robot()
        self.policy: Policy = load_policy(
            policy_dir, list(self.robot.joint_names), self.robot.mjcf_sha256
        )
        self.cfg = env_config_of(policy_dir)
        self._check_contract()
        self.lay = StateLayout(self.robot)
        m = self.robot.model
        self.foot_geoms = [
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"{side}_foot")
            for side in ("left", "right")
        ]
        self._compiled: dict[mdp.EnvConfig, tuple[Any, Any]] = {}

    def _check_contract(self) -> None:
        """The exported contract and the MDP rebuilt from provenance must agree."""
        c, cfg = self.policy.meta, self.cfg
        assert tuple(self.policy.joint_names) == self.robot.joint_names
        assert np.allclose(self.policy.action_scale, cfg.action_scale)
        clock = c["gait_clock"]
        assert abs(clock["cycle_s"] - cfg.clock.cycle_s) < 1e-9
        assert abs(clock["double_support_s"] - cfg.clock.double_support_s) < 1e-9
        assert abs(c["control_period_s"] - self.robot.control_period_s) < 1e-12
        assert np.allclose(c["commands"]["scale"], cfg.cmd_obs_scale)
        assert np.allclose(c["commands"]["lower"], cfg.cmd_lower)
        assert np.allclose(c["commands"]["upper"], cfg.cmd_upper)
        segs = {s["name"]: s for s in c["observation"]["segments"]}
        assert list(segs) == [n for n, _ in mdp.OBS_SEGMENTS]
        assert np.allclose(segs["yaw_rate"]["scale"], [cfg.yaw_rate_obs_scale])

    def _fns(self, cfg: mdp.EnvConfig) -> tuple[Any, Any]:
        if cfg not in self._compiled:
            self._compiled[cfg] = self._compile(cfg)
        return self._compiled[cfg]

    def _compile(self, cfg: mdp.EnvConfig) -> tuple[Any, Any]:
        rc = robot_consts(self.robot, cfg)
        lay = self.lay

        scale = jnp.array(cfg.cmd_obs_scale)

        @jax.jit
        def reset(state: jax.Array, sens: jax.Array, key: jax.Array, cmd: jax.Array):
            rs = robot_state_from_arrays(lay, state, sens)
            ms = mdp.reset_mdp(cfg, rc, rs, key)._replace(command=cmd)
            return ms, mdp.observation(cfg, rc, rs, ms, None)

        @jax.jit
        def step(
            state: jax.Array,
            sens: jax.Array,
            ms: mdp.MdpState,
            action: jax.Array,
            next_cmd: jax.Array,
        ):
            rs = robot_state_from_arrays(lay, state, sens)
            out = mdp.step_mdp(cfg, rc, rs, ms, action)
            # the evaluator sets the command itself (the MDP would resample it)
            out = out._replace(
                ms=out.ms._replace(command=next_cmd), obs=out.obs.at[CMD].set(next_cmd * scale)
            )
            phase = mdp.clock_phase(cfg.clock, ms.tick + 1, rc.dt)
            vel = jnp.concatenate(
                [
                    mdp.heading_frame(rs.base_quat, rs.base_linvel),
                    mdp.quat_rotate(rs.base_quat, rs.gyro)[2:3],
                ]
            )
            extra = {
                "stance": mdp.target_stance(cfg, phase, ms.command),
                "contact": mdp.contact(rs, rc),
                "vel": vel,
                "foot_speed": jnp.linalg.norm(rs.foot_linvel[:, :2], axis=-1),
                "fell": mdp.terminated(cfg, rc, rs),
                "reasons": mdp.termination_reasons(cfg, rc, rs),
            }
            return out, extra

        return reset, step

    def contact_slip(self, m: mujoco.MjModel, d: mujoco.MjData) -> list[float]:
        """Per foot, the mean horizontal speed of the sole at its floor contact points: what
        slides. The sole site's own speed also counts the foot rolling over its toe or heel."""
        vel = np.zeros(6)
        out = []
        for g in self.foot_geoms:
            mujoco.mj_objectVelocity(m, d, mujoco.mjtObj.mjOBJ_GEOM, g, vel, 0)
            speeds = []
            for c in d.contact[: d.ncon]:
                if g not in (c.geom1, c.geom2):
                    continue
                v = vel[3:] + np.cross(vel[:3], c.pos - d.geom_xpos[g])
                speeds.append(float(np.hypot(v[0], v[1])))
            out.append(float(np.mean(speeds)) if speeds else 0.0)
        return out

    def run(
        self,
        command: Any,
        duration_s: float = 20.0,
        dr: bool = False,
        seed: int = 0,
        pushes: tuple[Push, ...] = (),
        frames: list[np.ndarray] | None = None,
        frame_every: int = 0,
    ) -> Trace:
        """One episode from the standing keyframe. `command` is (vx, vy, yaw) or a function of
        time returning it. The command is written into the MDP state each tick (a fixed
        command, never resampled)."""
        cfg = replace(
            self.cfg,
            dr=replace(self.cfg.dr, enabled=dr, push_velocity=0.0),
            cmd_resample_s=1e6,
            cmd_change_s=None,
        )
        reset, step = self._fns(cfg)
        r = self.robot
        if dr:
            from reemc_train.backend_native import randomize_model

            m = randomize_model(r, cfg, jax.random.PRNGKey(seed))
        else:
            m = r.model
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, STAND_KEY))
        mujoco.mj_forward(m, d)
        lat = (
            int(
                np.random.default_rng(seed).integers(
                    cfg.dr.latency_substeps[0], cfg.dr.latency_substeps[1] + 1
                )
            )
            if dr
            else 0
        )

        def vec() -> np.ndarray:
            return np.concatenate([[0.0], d.qpos, d.qvel])

        cmd_at = command if callable(command) else (lambda _t, c=tuple(command): c)
        ms, obs = reset(
            vec(),
            d.sensordata.copy(),
            jax.random.PRNGKey(seed),
            np.asarray(cmd_at(0.0), np.float32),
        )
        history = np.tile(r.default_q, (actuation.history_depth(lat, r.control_substeps), 1))
        base_id = 1
        renderer = None
        if frames is not None:
            renderer = mujoco.Renderer(m, 360, 480)
        tr = Trace()
        push_world: dict[int, np.ndarray] = {}  # each push's force in the world, fixed at onset
        n = int(round(duration_s / r.control_period_s))
        for k in range(n):
            t = k * r.control_period_s
            action = self.policy.action(np.asarray(obs))
            history = actuation.push_target(history, self.policy.target(action), np)
            ctrl = actuation.substep_targets(history, lat, r.control_substeps, np)
            for j in range(r.control_substeps):
                ts = t + j * m.opt.timestep
                d.ctrl[:] = ctrl[j]
                d.xfrc_applied[base_id, :] = 0.0
                for i, p in enumerate(pushes):
                    if p.start_s <= ts < p.start_s + p.duration_s:
                        if i not in push_world:
                            psi = float(mdp.yaw(d.qpos[3:7]))
                            rot = np.array(
                                [[np.cos(psi), -np.sin(psi)], [np.sin(psi), np.cos(psi)]]
                            )
                            push_world[i] = rot @ np.asarray(p.force_xy)
                        d.xfrc_applied[base_id, 0:2] = push_world[i]
                mujoco.mj_step(m, d)
            cmd_now = ms.command
            out, ex = step(
                vec(),
                d.sensordata.copy(),
                ms,
                action,
                np.asarray(cmd_at(t + r.control_period_s), np.float32),
            )
            ms, obs = out.ms, out.obs
            ex = jax.device_get(ex)
            tr.t.append(t + r.control_period_s)
            tr.cmd.append(np.asarray(cmd_now).tolist())
            tr.vel.append(np.asarray(ex["vel"]).tolist())
            tr.base.append(d.qpos[:3].tolist())
            tr.contact.append(np.asarray(ex["contact"]).tolist())
            tr.stance.append(np.asarray(ex["stance"]).tolist())
            tr.foot_speed.append(np.asarray(ex["foot_speed"]).tolist())
            tr.contact_slip.append(self.contact_slip(m, d))
            if renderer is not None and frame_every and k % frame_every == 0:
                renderer.update_scene(d, camera="track")
                frames.append(renderer.render().copy())
            if bool(ex["fell"]):
                tr.fell, tr.fall_time = True, t + r.control_period_s
                tr.fall_reasons = [k for k, v in ex["reasons"].items() if bool(v)]
                break
        return tr


def summarize(tr: Trace) -> dict[str, Any]:
    t = np.asarray(tr.t)
    keep = t >= SETTLE_S
    cmd, vel = np.asarray(tr.cmd), np.asarray(tr.vel)
    contact, stance = np.asarray(tr.contact, bool), np.asarray(tr.stance, bool)
    fs = np.asarray(tr.foot_speed)
    cs = np.asarray(tr.contact_slip)
    base = np.asarray(tr.base)
    if keep.sum() == 0:
        keep = np.ones_like(t, bool)
    err = np.abs(cmd[keep] - vel[keep]).mean(axis=0)
    err_full = np.abs(cmd - vel).mean(axis=0)
    match = (contact[keep] == stance[keep]).mean(axis=0)
    loaded = max(contact[keep].sum(), 1)
    slip = float((cs[keep] * contact[keep]).sum() / loaded)
    site = float((fs[keep] * contact[keep]).sum() / loaded)
    return {
        "command": cmd[0].tolist(),
        "fell": tr.fell,
        "fall_time_s": tr.fall_time,
        "fall_reasons": tr.fall_reasons,
        "duration_s": float(t[-1]) if len(t) else 0.0,
        "err_vx": float(err[0]),
        "err_vy": float(err[1]),
        "err_yaw": float(err[2]),
        "err_vx_full": float(err_full[0]),
        "err_vy_full": float(err_full[1]),
        "err_yaw_full": float(err_full[2]),
        "mean_vx": float(vel[keep, 0].mean()),
        "mean_vy": float(vel[keep, 1].mean()),
        "mean_yaw": float(vel[keep, 2].mean()),
        "contact_match_left": float(match[0]),
        "contact_match_right": float(match[1]),
        "stance_slip_m_s": slip,
        "stance_site_speed_m_s": site,
        "base_height_mean": float(base[keep, 2].mean()),
        "drift_xy_m": float(np.linalg.norm(base[-1, :2] - base[0, :2])),
        "max_excursion_xy_m": float(np.linalg.norm(base[:, :2] - base[0, :2], axis=1).max()),
    }


def grid_pass(s: dict[str, Any]) -> bool:
    """The whole 20 s counts, the start from standing included ("walked for 20 s")."""
    return (
        (not s["fell"])
        and s["err_vx_full"] <= 0.1
        and s["err_vy_full"] <= 0.1
        and s["err_yaw_full"] <= 0.1
    )


def push_trials(ev: Evaluator, dr: bool, quick: bool) -> dict[str, Any]:
    """50 N for 0.2 s, lateral, while walking at 0.5 m/s: both sides at each of 10 points of
    the 1 s gait cycle (onsets 5.0 ... 5.9 s), 4 s and more after the push to show a fall."""
    trials = []
    phases = (0, 3, 6) if quick else range(10)
    for i in phases:
        for side in (1.0, -1.0):
            start = 5.0 + 0.1 * i
            tr = ev.run(
                (0.5, 0.0, 0.0),
                10.0,
                dr=dr,
                seed=100 + 2 * i + (side < 0),
                pushes=(Push(start, PUSH_S, (0.0, PUSH_N * side)),),
            )
            trials.append(
                {
                    "start_s": start,
                    "force_y_heading_frame": PUSH_N * side,
                    "fell": tr.fell,
                    "fall_reasons": tr.fall_reasons,
                }
            )
    return {"trials": trials, "survival_share": sum(not t["fell"] for t in trials) / len(trials)}


def evaluate(policy_dir: Path, out: Path, quick: bool = False, pictures: bool = True) -> dict:
    ev = Evaluator(policy_dir)
    out.mkdir(parents=True, exist_ok=True)
    grid = list(itertools.product(GRID_VX, GRID_VY, GRID_YAW))
    if quick:
        grid = [(1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.5, 0.0, 0.5)]
    report: dict[str, Any] = {"policy": str(policy_dir), "settle_s": SETTLE_S, "duration_s": 20.0}
    traces: dict[str, Trace] = {}
    for dr in (False, True):
        key = "dr_on" if dr else "dr_off"
        rows = []
        for i, c in enumerate(grid):
            tr = ev.run(c, 20.0, dr=dr, seed=i)
            s = summarize(tr)
            rows.append(s)
            if not dr:
                traces[str(c)] = tr
        n = len(rows)
        report[key] = {
            "grid": rows,
            "no_fall_share": sum(not r["fell"] for r in rows) / n,
            "tracking_pass_share": sum(grid_pass(r) for r in rows) / n,
            "forward_1ms": next((r for r in rows if r["command"] == [1.0, 0.0, 0.0]), None),
            "standing": next((r for r in rows if r["command"] == [0.0, 0.0, 0.0]), None),
            "push_50N_0.2s": push_trials(ev, dr, quick),
        }
    (out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    if pictures:
        plot_tracking(report, traces, out)
        plot_contact_schedule(
            traces.get(str((1.0, 0.0, 0.0))) or next(iter(traces.values())),
            out / "contact_schedule.png",
        )
        filmstrip(ev, out / "filmstrip.png")
    return report


def plot_tracking(report: dict[str, Any], traces: dict[str, Trace], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = report["dr_off"]["grid"]
    fig, ax = plt.subplots(1, 4, figsize=(17, 4))
    for i, (name, lim) in enumerate(
        (("vx", (-0.4, 1.1)), ("vy", (-0.4, 0.4)), ("yaw", (-0.6, 0.6)))
    ):
        c = [r["command"][i] for r in rows]
        m = [r[f"mean_{name}"] for r in rows]
        col = ["tab:red" if r["fell"] else "tab:blue" for r in rows]
        ax[i].scatter(c, m, c=col, alpha=0.7)
        ax[i].plot(lim, lim, "k--", lw=0.8)
        ax[i].set_xlabel(f"commanded {name}")
        ax[i].set_ylabel(f"measured {name} (mean after {SETTLE_S:.0f} s)")
        ax[i].grid(alpha=0.3)
    tr = traces.get(str((1.0, 0.0, 0.0)))
    if tr is not None:
        t, v, c = np.asarray(tr.t), np.asarray(tr.vel), np.asarray(tr.cmd)
        ax[3].plot(t, v[:, 0], label="measured vx")
        ax[3].plot(t, c[:, 0], "k--", label="commanded vx")
        ax[3].set_xlabel("t (s)")
        ax[3].set_ylabel("m/s")
        ax[3].legend()
        ax[3].grid(alpha=0.3)
        ax[3].set_title("forward 1.0 m/s")
    fig.suptitle("velocity tracking, plain MuJoCo, DR off (red: fell)")
    fig.tight_layout()
    fig.savefig(out / "tracking.png", dpi=90)
    plt.close(fig)


def plot_contact_schedule(tr: Trace, path: Path, seconds: float = 4.0) -> None:
    """Measured foot contact against the clock's stance/swing schedule (cf. the paper's gait
    phase figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(tr.t)
    sel = (t >= SETTLE_S) & (t < SETTLE_S + seconds)
    contact, stance = np.asarray(tr.contact)[sel], np.asarray(tr.stance)[sel]
    fig, ax = plt.subplots(2, 1, figsize=(10, 3.5), sharex=True)
    for i, foot in enumerate(("left", "right")):
        ax[i].fill_between(t[sel], 0, stance[:, i], step="post", alpha=0.3, label="clock: stance")
        ax[i].step(t[sel], contact[:, i] * 0.9, where="post", color="k", label="measured contact")
        ax[i].set_ylabel(foot)
        ax[i].set_yticks([])
    ax[0].legend(loc="upper right", fontsize=7)
    ax[1].set_xlabel("t (s)")
    fig.suptitle(f"foot contact vs gait clock, command {tr.cmd[0]}")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def filmstrip(ev: Evaluator, path: Path, n: int = 6) -> None:
    """REEM-C walking at 1.0 m/s (the paper's Fig. 2), offscreen."""
    from PIL import Image

    frames: list[np.ndarray] = []
    ev.run((1.0, 0.0, 0.0), 4.0 + n * 0.4, frames=frames, frame_every=20)
    frames = frames[-n:]
    if not frames:
        return
    strip = np.concatenate(frames, axis=1)
    Image.fromarray(strip).save(path)


def walking_rows(part: dict[str, Any]) -> list[dict[str, Any]]:
    """Grid commands that ask for motion and did not fall: where the gait is judged."""
    return [r for r in part["grid"] if not r["fell"] and any(c != 0.0 for c in r["command"])]


def gait_figures(part: dict[str, Any]) -> dict[str, float] | None:
    rows = walking_rows(part)
    if not rows:
        return None
    slip = [r["stance_slip_m_s"] for r in rows]
    worst = max(rows, key=lambda r: r["stance_slip_m_s"])
    return {
        "contact_match_left": float(np.mean([r["contact_match_left"] for r in rows])),
        "contact_match_right": float(np.mean([r["contact_match_right"] for r in rows])),
        "slip_mean": float(np.mean(slip)),
        "slip_worst": float(max(slip)),
        "slip_worst_command": worst["command"],
        "base_height": float(np.mean([r["base_height_mean"] for r in rows])),
    }


def verdicts(rep: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """The acceptance criteria of the first policy (issue 3), each (criterion, measured, met)."""
    out: list[tuple[str, str, bool]] = []
    for key, label in (("dr_off", "DR off"), ("dr_on", "DR on")):
        r = rep[key]
        f, st = r["forward_1ms"], r["standing"]
        if f is not None:
            out.append(
                (
                    f"{label}: 1.0 m/s forward, mean vx error <= 0.15 m/s over 20 s, no fall",
                    f"{f['err_vx_full']:.3f} m/s, fell={f['fell']}",
                    f["err_vx_full"] <= 0.15 and not f["fell"],
                )
            )
        out.append(
            (
                f"{label}: grid, >= 95 % of commands without a fall",
                f"{r['no_fall_share']:.0%}",
                r["no_fall_share"] >= 0.95,
            )
        )
        out.append(
            (
                f"{label}: grid, mean tracking error over 20 s <= 0.1 (vx, vy m/s; yaw rad/s)"
                " on >= 90 %",
                f"{r['tracking_pass_share']:.0%}",
                r["tracking_pass_share"] >= 0.90,
            )
        )
        if st is not None:
            ex = st["max_excursion_xy_m"]
            out.append(
                (
                    f"{label}: standing at zero command stays within 0.2 m of its start for"
                    " 20 s, no fall",
                    f"{ex:.3f} m (end {st['drift_xy_m']:.3f} m), fell={st['fell']}",
                    ex < 0.2 and not st["fell"],
                )
            )
        g = gait_figures(r)
        if g is not None:
            lo, hi = BASE_HEIGHT_BAND
            out += [
                (
                    f"{label}: feet follow the clock >= {GAIT_MATCH_MIN:.0%} of the time"
                    " (each foot, mean over walking commands)",
                    f"{g['contact_match_left']:.0%} / {g['contact_match_right']:.0%}",
                    min(g["contact_match_left"], g["contact_match_right"]) >= GAIT_MATCH_MIN,
                ),
                (
                    f"{label}: stance-foot slip <= {SLIP_MEAN_MAX} m/s mean and"
                    f" <= {SLIP_WORST_MAX} m/s on every walking command",
                    f"{g['slip_mean']:.3f} mean, {g['slip_worst']:.3f} worst at"
                    f" ({', '.join(f'{x:+.1f}' for x in g['slip_worst_command'])})",
                    g["slip_mean"] <= SLIP_MEAN_MAX and g["slip_worst"] <= SLIP_WORST_MAX,
                ),
                (
                    f"{label}: base height {lo}-{hi} m (mean over walking commands)",
                    f"{g['base_height']:.3f} m",
                    lo <= g["base_height"] <= hi,
                ),
            ]
        p = r.get("push_50N_0.2s")
        if p is not None:
            out.append(
                (
                    f"{label}: lateral push {PUSH_N:.0f} N for {PUSH_S} s at 0.5 m/s survived"
                    f" in >= 80 % of {len(p['trials'])} trials",
                    f"{p['survival_share']:.0%}",
                    p["survival_share"] >= 0.8,
                )
            )
    return out


def write_readme(policy_dir: Path, rep: dict[str, Any], eval_dir: Path) -> None:
    """The policy's README: how it was made and how well it walks, from provenance and report."""
    prov = json.loads((policy_dir / "provenance.json").read_text())
    meta = json.loads((policy_dir / "policy.json").read_text())
    env = prov["env_config"]
    rel = eval_dir.relative_to(policy_dir) if eval_dir.is_relative_to(policy_dir) else eval_dir
    hours = prov.get("wall_time_s", 0) / 3600
    lines = [
        f"# {meta['name']}",
        "",
        "A REEM-C velocity-walking policy in the project's contract format (docs/CONTRACT.md).",
        "",
        "## How it was made",
        "",
        f"- Brax PPO ({prov.get('backend')} physics backend), {prov.get('env_steps', 0):,} env"
        f" steps, {prov.get('num_envs')} parallel envs, {hours:.2f} h wall time on"
        f" {prov.get('hardware')}.",
        f"- Source run `{prov.get('source_run')}`, git commit `{prov.get('git_commit')}`.",
        f"- Gait clock: double support {meta['gait_clock']['double_support_s']} s, single support"
        f" {meta['gait_clock']['single_support_s']} s (cycle {meta['gait_clock']['cycle_s']} s).",
        f"- Domain randomisation during training: {'on' if env['dr']['enabled'] else 'off'}"
        f" (friction {env['dr']['friction']}, link masses x{env['dr']['mass_scale']}, payload"
        f" {env['dr']['base_mass_add_kg']} kg, kp x{env['dr']['kp_scale']},"
        f" kd x{env['dr']['kd_scale']},"
        f" latency {env['dr']['latency_substeps']} x 5 ms, pushes {env['dr']['push_velocity']} m/s"
        f" every {env['dr']['push_interval_s']} s, sensor noise).",
        "- Reward weights at export: "
        + ", ".join(f"{k} {v:g}" for k, v in prov["reward_weights"].items())
        + ".",
    ]
    for c in prov.get("changes", []):
        what = {**c.get("reward_weights", {}), **c.get("env", {})}
        changed = ", ".join(f"{k} {old} → {new}" for k, (old, new) in what.items())
        lines.append(f"- Changed at {c['at_env_steps']:,} steps: {changed}. {c['note']}")
    lines += [
        "",
        "## How well it walks",
        "",
        "Plain MuJoCo (not MJX), from the exported files only (`reemc-eval`), domain"
        " randomisation off and then on (one physics draw per command: friction, masses, payload,"
        " gains, latency, sensor noise). Each command is held for 20 s from the standing keyframe."
        " Tracking error is the mean over every 20 ms tick of |commanded - measured| (heading-"
        "frame vx, vy; world yaw rate), so the sway within a step counts; the grid and forward"
        " criteria use the whole 20 s. A fall is any training termination (base below"
        " 0.7 m, tilt over 0.8 rad, a joint 0.05 rad past its limit, feet crossed). The gait is"
        " judged over the grid's walking commands that did not fall; slip is the mean horizontal"
        " speed of the sole at its floor contact points while the foot carries more than 5 % of"
        " body weight (report.json also has `stance_site_speed_m_s`, the sole site's speed, which"
        " also counts the foot rolling over toe or heel). Pushes: both sides at 10 points of the"
        " gait cycle.",
        "",
        "| criterion | measured | |",
        "|---|---|---|",
    ]
    for crit, got, ok in verdicts(rep):
        lines.append(f"| {crit} | {got} | {'met' if ok else '**missed**'} |")
    for key, label in (("dr_off", "DR off"), ("dr_on", "DR on")):
        lines += [
            "",
            f"Per command ({label}): mean measured after the first {SETTLE_S:.0f} s, errors over"
            " the whole 20 s.",
            "",
            "| vx, vy, yaw | measured vx, vy, yaw | err vx, vy, yaw | slip m/s | fell |",
            "|---|---|---|---|---|",
        ]
        for r in rep[key]["grid"]:
            c = ", ".join(f"{x:+.1f}" for x in r["command"])
            m = f"{r['mean_vx']:+.2f}, {r['mean_vy']:+.2f}, {r['mean_yaw']:+.2f}"
            e = f"{r['err_vx_full']:.2f}, {r['err_vy_full']:.2f}, {r['err_yaw_full']:.2f}"
            why = ", ".join(r.get("fall_reasons", []))
            fell = f"yes at {r['fall_time_s']:.1f} s ({why})" if r["fell"] else "no"
            lines.append(f"| {c} | {m} | {e} | {r['stance_slip_m_s']:.2f} | {fell} |")
    lines += [
        "",
        f"![tracking]({rel}/tracking.png)",
        "",
        f"![contact schedule]({rel}/contact_schedule.png)",
        "",
        f"![filmstrip]({rel}/filmstrip.png)",
        "",
        "Full numbers: `" + str(rel / "report.json") + "`.",
        "",
    ]
    (policy_dir / "README.md").write_text("\n".join(lines))


SUMMARY_START = "<!-- policy-summary:start (written by reemc-eval --summary-into) -->"
SUMMARY_END = "<!-- policy-summary:end -->"


def summary_markdown(policy_dir: Path, rep: dict[str, Any]) -> str:
    """A short paragraph for the project README: what the policy is and which targets it meets,
    written from the report so the README never restates numbers by hand."""
    prov = json.loads((policy_dir / "provenance.json").read_text())
    meta = json.loads((policy_dir / "policy.json").read_text())
    v = verdicts(rep)
    met = [f"{c} ({g})" for c, g, ok in v if ok]
    missed = [f"{c} ({g})" for c, g, ok in v if not ok]
    hours = prov.get("wall_time_s", 0) / 3600
    out = [
        f"The shipped policy, `{policy_dir.as_posix()}` ({meta['name']}: "
        f"{prov.get('env_steps', 0) / 1e6:.1f}M steps, {prov.get('num_envs')} envs, {hours:.1f} h"
        f" on {prov.get('hardware')}), evaluated in plain MuJoCo from its exported files, meets"
        f" {len(met)} of {len(v)} targets" + (" — all of them." if not missed else "."),
        "",
    ]
    if missed:
        out += ["Missed:", ""] + [f"- {m}" for m in missed] + [""]
    out += ["Met:", ""] + [f"- {m}" for m in met] + [""]
    out.append(f"Its [README]({policy_dir.as_posix()}/README.md) has every figure.")
    return "\n".join(out)


def write_summary_into(readme: Path, policy_dir: Path, rep: dict[str, Any]) -> None:
    text = readme.read_text()
    if SUMMARY_START not in text or SUMMARY_END not in text:
        raise SystemExit(f"{readme}: no {SUMMARY_START!r} ... {SUMMARY_END!r} block to replace")
    head, rest = text.split(SUMMARY_START, 1)
    _, tail = rest.split(SUMMARY_END, 1)
    body = summary_markdown(policy_dir, rep)
    readme.write_text(f"{head}{SUMMARY_START}\n{body}\n{SUMMARY_END}{tail}")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("policy", type=Path)
    p.add_argument("--out", type=Path, help="default: <policy>/eval")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--no-pictures", action="store_true")
    p.add_argument("--readme", action="store_true", help="write <policy>/README.md from the report")
    p.add_argument(
        "--summary-into",
        type=Path,
        metavar="README",
        help="replace the policy-summary block of this README (the project's) from the report",
    )
    p.add_argument(
        "--from-report",
        action="store_true",
        help="reuse <out>/report.json instead of evaluating again (README and summary only)",
    )
    a = p.parse_args(argv)
    out = a.out or a.policy / "eval"
    if a.from_report:
        rep = json.loads((out / "report.json").read_text())
    else:
        rep = evaluate(a.policy, out, a.quick, not a.no_pictures)
    if a.readme:
        write_readme(a.policy, rep, out)
    if a.summary_into:
        write_summary_into(a.summary_into, a.policy, rep)
    for k in ("dr_off", "dr_on"):
        r = rep[k]
        f = r["forward_1ms"]
        print(
            f"{k}: no-fall {r['no_fall_share']:.0%}, tracking pass {r['tracking_pass_share']:.0%}"
            + (f", 1.0 m/s: err_vx over 20 s {f['err_vx_full']:.3f} fell {f['fell']}" if f else "")
            + (
                f", push survival {r['push_50N_0.2s']['survival_share']:.0%}"
                if "push_50N_0.2s" in r
                else ""
            )
        )
    for crit, got, ok in verdicts(rep):
        print(f"  [{'met' if ok else 'MISSED'}] {crit}: {got}")


if __name__ == "__main__":
    main()
