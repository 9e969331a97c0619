"""The run folder: checkpoint, metrics log, learning curves, change log and provenance facts.

    <run>/config.json     the run's configuration (`config.config_dict`)
    <run>/checkpoint.pkl  `TrainState` (either route writes the same fields), atomic
    <run>/metrics.csv     one row per PPO iteration (or MJX eval)
    <run>/curves.png      learning curves
    <run>/changes.json    every configuration change of the run, when and why

A leaf module below the trainers, the exporter and the evaluator: nothing here knows a physics
backend.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import pickle
import platform
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from reemc_train import box_draw, mdp
from reemc_train.config import (
    SETTABLE_DR,
    SETTABLE_ENV,
    PPOConfig,
    env_config_from_dict,
    parse_value,
    ppo_config_from_dict,
)


class TrainState(NamedTuple):
    params: Any  # brax ppo_losses.PPONetworkParams
    normalizer: Any  # brax running_statistics.RunningStatisticsState
    opt_state: Any
    env_steps: int
    iteration: int
    wall_s: float
    key: jax.Array


def brax_params(ts: TrainState) -> tuple[Any, Any, Any]:
    """The `params` triple `brax.training.agents.ppo.train` returns."""
    return (ts.normalizer, ts.params.policy, ts.params.value)


def save_checkpoint(path: Path, ts: TrainState, meta: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    with open(tmp, "wb") as f:
        pickle.dump({"state": jax.device_get(ts._asdict()), "meta": meta}, f)
    tmp.replace(path)  # atomic: a crash mid-write never corrupts the last checkpoint


def load_checkpoint(path: Path) -> tuple[TrainState, dict[str, Any]]:
    with open(path, "rb") as f:
        blob = pickle.load(f)
    return TrainState(**blob["state"]), blob["meta"]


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


EPISODE_COLUMNS = ("episode_return", "episode_length", "fall_share")


WARMUP_EPISODES = 3


def warmup_iterations(episode_s: float, control_period_s: float, unroll_length: int) -> int:
    """Iterations after every env was reset (a start or a resume) before the episode statistics
    mean the policy again: for one episode length only short episodes can end, and the ends
    stay bunched by the common start for a few more (three episode lengths: v2's curves still
    dipped at each resume with one). Until then they read low (return, length) or high (fall
    share) because of the reset."""
    return WARMUP_EPISODES * math.ceil(episode_s / control_period_s / max(unroll_length, 1))


def is_reset_row(row: dict[str, str], unroll_length: int) -> bool:
    """The first iteration after every env was reset: marked `envs_reset` (the native route,
    since 2026-12-24); in older rows, no finished episode (NaN) or a mean finished-episode
    length within one unroll (every episode that ended, ended in the iteration's own steps,
    which a trained policy shows only straight after a reset)."""
    if row.get("envs_reset") not in (None, ""):
        return float(row["envs_reset"]) > 0
    ret, length = row.get("episode_return"), row.get("episode_length")
    if ret in (None, "") or math.isnan(float(ret)):
        return True
    return length not in (None, "") and float(length) <= unroll_length


def curve_mask(rows: list[dict[str, str]], warmup: int, unroll_length: int = 0) -> list[bool]:
    """Which rows' episode statistics to plot: not the `warmup` iterations from a reset row."""
    keep, since = [], None
    for r in rows:
        it = int(float(r.get("iteration") or 0))
        if warmup and is_reset_row(r, unroll_length):
            since = it
        keep.append(since is None or it - since >= warmup)
    return keep


def rolling_median(y: list[float], window: int = 25) -> list[float]:
    """A centred running median over the finite points (NaN where a point is not finite)."""
    a = np.asarray(y, dtype=float)
    ok = np.flatnonzero(np.isfinite(a))
    out = np.full(a.shape, np.nan)
    h = window // 2
    for j, i in enumerate(ok):
        out[i] = np.median(a[ok[max(0, j - h) : j + h + 1]])
    return out.tolist()


def plot_curves(
    metrics_csv: Path,
    out_png: Path,
    warmup: int = 0,
    changes: list[dict[str, Any]] | None = None,
    upto_steps: float | None = None,
    unroll_length: int = 0,
) -> None:
    """The run's curves: each raw value faint, its running median bold. The episode statistics
    skip `warmup` iterations after each reset of every env (`warmup_iterations`; otherwise every
    resume draws a spike), and dotted lines mark the env steps of the run's `changes`."""
    # matplotlib only where a picture is drawn: a training step or a checkpoint load need not
    # pay its import
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(metrics_csv) as f:
        rows = list(csv.DictReader(f))
    if upto_steps is not None:
        rows = [r for r in rows if float(r["env_steps"]) <= upto_steps]
    if not rows:
        return
    x = [float(r["env_steps"]) / 1e6 for r in rows]
    keep = curve_mask(rows, warmup, unroll_length)

    def col(k: str) -> list[float]:
        v = [float(r[k]) if r.get(k) not in (None, "") else math.nan for r in rows]
        return (
            [a if ok else math.nan for a, ok in zip(v, keep, strict=True)]
            if k in (EPISODE_COLUMNS)
            else v
        )

    def curve(a: Any, k: str, label: str | None = None) -> None:
        y = col(k)
        (line,) = a.plot(x, y, alpha=0.25, lw=0.6)
        a.plot(x, rolling_median(y), color=line.get_color(), lw=1.4, label=label)

    fig, ax = plt.subplots(2, 2, figsize=(13, 8))
    curve(ax[0, 0], "episode_return")
    ax[0, 0].set_title("episode return")
    curve(ax[0, 1], "episode_length")
    ax[0, 1].set_title("episode length (control steps)")
    curve(ax[1, 0], "fall_share")
    ax[1, 0].set_title("share of episode ends that are falls")
    for n in mdp.REWARD_NAMES:
        curve(ax[1, 1], f"reward/{n}", label=n)
    ax[1, 1].set_title("reward terms (weighted, mean per step)")
    ax[1, 1].legend(fontsize=6, ncol=2)
    marks = sorted(
        {float(c["at_env_steps"]) / 1e6 for c in changes or [] if c.get("at_env_steps") is not None}
    )
    marks = [m for m in marks if x[0] <= m <= x[-1]]
    for a in ax.flat:
        for m in marks:
            a.axvline(m, color="grey", ls=":", lw=0.8)
        a.set_xlabel("env steps (M)" + ("; dotted: a logged change" if marks else ""))
        a.grid(alpha=0.3)
    if warmup:
        fig.suptitle(
            f"faint: per iteration; bold: running median of 25; episode statistics skip the"
            f" {warmup} iterations after each reset of every env (start or resume)",
            fontsize=9,
        )
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)


def read_changes(run: Path) -> list[dict[str, Any]]:
    """The run's changes.json ([] when it has none)."""
    f = run / "changes.json"
    return json.loads(f.read_text()) if f.exists() else []


def log_change(run: Path, entry: dict[str, Any]) -> None:
    """Append one entry to the run's changes.json."""
    log = read_changes(run)
    log.append(entry)
    (run / "changes.json").write_text(json.dumps(log, indent=1) + "\n")


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def change_run(
    run: Path,
    saved: dict[str, Any],
    env_cfg: mdp.EnvConfig,
    reward_changes: list[str],
    env_changes: list[str],
) -> mdp.EnvConfig:
    """Change reward weights or reward-shaping settings of a run in progress, recording when and
    why in changes.json (REEMC_CHANGE_NOTE gives the why)."""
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
        weights[k] = parse_value(f"--set-reward {k}", v, getattr(env_cfg.rewards, k))
    settings: dict[str, Any] = {}
    dr: dict[str, Any] = {}
    for c in env_changes:
        k, v = c.split("=", 1)
        if k.startswith("dr."):
            name = k[3:]
            if name not in SETTABLE_DR:
                raise SystemExit(
                    f"--set: {k!r} cannot be changed in a run; these can: dr.<{SETTABLE_DR}>"
                )
            dr[name] = parse_value(f"--set {k}", v, getattr(env_cfg.dr, name))
            if name == "box_mixture" and sum(dr[name]) <= 0.0:
                raise SystemExit(f"--set {k}: shares of {box_draw.KINDS}, not all zero; got {v}")
            if name.endswith("_prob") and not 0.0 <= dr[name] <= 1.0:
                raise SystemExit(f"--set {k}: a probability, in [0, 1]; got {dr[name]}")
            continue
        if k not in SETTABLE_ENV:
            raise SystemExit(f"--set: {k!r} cannot be changed in a run; these can: {SETTABLE_ENV}")
        settings[k] = parse_value(f"--set {k}", v, getattr(env_cfg, k))
        if k == "cmd_change_s" and not 0.0 < settings[k][0] <= settings[k][1]:
            raise SystemExit(f"--set {k}: seconds lo,hi with 0 < lo <= hi; got {v}")
        if k.endswith("_prob") and not 0.0 <= settings[k] <= 1.0:
            raise SystemExit(f"--set {k}: a probability, in [0, 1]; got {settings[k]}")
    entry: dict[str, Any] = {"at_env_steps": steps, "time": _now()}
    if weights:
        entry["reward_weights"] = {k: [getattr(env_cfg.rewards, k), v] for k, v in weights.items()}
    if settings:
        entry["env"] = {k: [getattr(env_cfg, k), v] for k, v in settings.items()}
    if dr:
        entry["dr"] = {k: [getattr(env_cfg.dr, k), v] for k, v in dr.items()}
    entry["note"] = os.environ.get("REEMC_CHANGE_NOTE", "")
    env_cfg = dataclasses.replace(
        env_cfg,
        rewards=dataclasses.replace(env_cfg.rewards, **weights),
        dr=dataclasses.replace(env_cfg.dr, **dr),
        **settings,
    )
    saved["env"] = dataclasses.asdict(env_cfg)
    (run / "config.json").write_text(json.dumps(saved, indent=1))
    log_change(run, entry)
    print(f"run changed at {steps:,} steps: {weights} {settings} {dr}")
    return env_cfg


def log_ppo_change(run: Path, steps: int, old: PPOConfig, new: PPOConfig) -> None:
    """Record a change of the learner (e.g. the critic's input) in changes.json."""
    o, n = dataclasses.asdict(old), dataclasses.asdict(new)
    diff = {k: [o[k], v] for k, v in n.items() if o[k] != v}
    if diff:
        entry = {"at_env_steps": steps, "time": _now(), "ppo": diff}
        log_change(run, {**entry, "note": os.environ.get("REEMC_CHANGE_NOTE", "")})


def init_from(run: Path, source: Path, env_cfg: mdp.EnvConfig) -> PPOConfig:
    """Start `run` from `source`'s checkpoint: copy it with its metrics and changes, and log
    the new environment configuration as a change at the checkpoint's steps. The networks and
    PPO settings are the source's (they must match its parameters)."""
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
    log_change(
        run,
        {
            "at_env_steps": steps,
            "time": _now(),
            "init_from": str(source),
            "env": diff,
            "dr": dr_diff,
            "note": os.environ.get("REEMC_CHANGE_NOTE", ""),
        },
    )
    print(f"run starts from {ckpt} at {steps:,} steps; changed: {sorted(diff) + sorted(dr_diff)}")
    return ppo_config_from_dict(src_cfg["ppo"])
