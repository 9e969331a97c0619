"""The preflight's figures: a heatmap per group (box axis, corners, pushes, faults), the worst
run's tracking plot and its filmstrip (its recorded ground truth and joint positions replayed in
MuJoCo, rendered offscreen through EGL, as `reemc_train.evaluate` renders its filmstrip)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from reemc_tools.preflight.report import (
    FALL_HEIGHT_M,
    TRACKING_LIMIT,
    Heatmap,
    RunData,
    ScenarioResult,
    heading_velocity,
)


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def heatmap_png(h: Heatmap, path: Path, title: str = "", row_h: float = 0.55) -> None:
    """Rows = the group's values, columns = commands; colour = tracking error (limit in the
    middle of the scale), a red cell with "FELL" where the robot fell."""
    plt = _plt()
    from matplotlib.colors import LinearSegmentedColormap

    err = np.array([[np.nan if v is None else v for v in row] for row in h.error], dtype=float)
    fig_w = 2.2 + 1.45 * len(h.cols)
    fig_h = 1.3 + row_h * len(h.rows)
    fig, ax = plt.subplots(figsize=(fig_w, fig_h), constrained_layout=True)
    cmap = LinearSegmentedColormap.from_list(
        "trk", ["#1a9850", "#fee08b", "#f46d43"]
    ).with_extremes(bad="#dddddd")
    im = ax.imshow(err, cmap=cmap, vmin=0.0, vmax=2 * TRACKING_LIMIT, aspect="auto")
    for i in range(len(h.rows)):
        for j in range(len(h.cols)):
            f = h.fell[i][j]
            if f is None:
                ax.text(j, i, "–", ha="center", va="center", fontsize=8, color="0.4")
            elif f:
                ax.add_patch(
                    plt.Rectangle((j - 0.5, i - 0.5), 1, 1, color="#b2182b", ec="white", lw=1)
                )
                note = h.notes[i][j] if h.notes else ""
                sep = "\n" if row_h >= 0.5 else " "
                ax.text(
                    j,
                    i,
                    "FELL" + (sep + note if note else ""),
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white",
                    fontweight="bold",
                )
            else:
                v = err[i, j]
                label = "no data" if np.isnan(v) else f"{v:.3f}"
                ax.text(j, i, label, ha="center", va="center", fontsize=8)
    ax.set_xticks(range(len(h.cols)), h.cols, fontsize=8)
    ax.set_yticks(range(len(h.rows)), h.rows, fontsize=8)
    ax.set_xlabel("command")
    if h.axis != "all scenarios":
        ax.set_ylabel(h.axis)
    cb = fig.colorbar(im, ax=ax, shrink=0.9)
    cb.set_label(f"tracking error (limit {TRACKING_LIMIT})", fontsize=8)
    cb.ax.axhline(TRACKING_LIMIT, color="k", lw=1)
    ax.set_title(title or h.axis, fontsize=9)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def tracking_png(res: ScenarioResult, run: RunData, path: Path) -> None:
    """Command vs measured (heading frame) vx, vy, yaw rate, base height and the xy path."""
    plt = _plt()
    vel = heading_velocity(run)
    t = run.t
    fig, ax = plt.subplots(5, 1, figsize=(9, 11), constrained_layout=True)
    for k, lab in enumerate(("vx (m/s)", "vy (m/s)", "yaw rate (rad/s)")):
        ax[k].plot(t, vel[:, k], lw=0.8, label="measured (ground truth, heading frame)")
        ax[k].plot(t, run.command[:, k], lw=1.5, label="command (scenario)")
        ax[k].set_ylabel(lab)
    ax[0].legend(loc="upper right", fontsize=8)
    ax[3].plot(t, run.pos[:, 2], lw=0.8)
    ax[3].axhline(FALL_HEIGHT_M, color="r", ls="--", lw=0.8)
    ax[3].set_ylabel("base z (m)")
    for a in ax[:4]:
        if res.walking_since_s is not None:
            a.axvline(res.walking_since_s, color="0.6", lw=0.6)
            a.axvspan(res.walking_since_s, res.walking_since_s + 2.0, color="0.9", lw=0)
        if res.fall_time_s is not None:
            a.axvline(res.fall_time_s, color="r", lw=1.0)
        a.set_xlabel("sim time (s)")
    ax[4].plot(run.pos[:, 0], run.pos[:, 1])
    ax[4].set_aspect("equal", adjustable="datalim")
    ax[4].set_xlabel("x (m)")
    ax[4].set_ylabel("y (m)")
    e = "–" if res.tracking_error is None else f"{res.tracking_error:.3f}"
    fell = f"fell at {res.fall_time_s:.2f} s" if res.fell else "no fall"
    fig.suptitle(f"{res.name}: {fell}, worst tracking error {e}", fontsize=10)
    fig.savefig(path, dpi=90)
    plt.close(fig)


def filmstrip_png(
    track: dict[str, Any],
    path: Path,
    t_end: float | None = None,
    n: int = 6,
    span_s: float = 3.0,
    size: tuple[int, int] = (300, 240),
) -> bool:
    """Replay the recorded base pose and joint positions in MuJoCo and render `n` frames over
    the last `span_s` seconds before `t_end` (the fall + 0.5 s, else the end). False when
    offscreen rendering is not available here."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    import mujoco
    from PIL import Image
    from sim_bridge.model import MODEL_PATH

    t = np.asarray(track["t"])
    if len(t) == 0:
        return False
    order = np.argsort(t)
    t = t[order]
    pos, quat = np.asarray(track["pos"])[order], np.asarray(track["quat"])[order]
    jt, jq = np.asarray(track["joint_t"]), np.asarray(track["joint_q"])
    names = [str(s) for s in track["joint_names"]]
    m = mujoco.MjModel.from_xml_path(str(MODEL_PATH))
    d = mujoco.MjData(m)
    adr = [int(m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, nm)]) for nm in names]
    end = float(t[-1]) if t_end is None else min(float(t[-1]), t_end)
    times = np.linspace(max(float(t[0]), end - span_s), end, n)
    try:
        r = mujoco.Renderer(m, size[1], size[0])
    except Exception:  # no EGL / GL here
        return False
    frames = []
    try:
        for ts in times:
            i = int(np.clip(np.searchsorted(t, ts), 0, len(t) - 1))
            mujoco.mj_resetData(m, d)
            d.qpos[0:3], d.qpos[3:7] = pos[i], quat[i]
            if len(jt):
                k = int(np.clip(np.searchsorted(jt, ts), 0, len(jt) - 1))
                for a, q in zip(adr, jq[k], strict=True):
                    d.qpos[a] = q
            mujoco.mj_forward(m, d)
            r.update_scene(d, camera="track")
            frames.append(r.render().copy())
    finally:
        r.close()
    Image.fromarray(np.concatenate(frames, axis=1)).save(path)
    return True


def overview_png(results: Sequence[ScenarioResult], path: Path, title: str) -> None:
    """Every scenario in one heatmap (a row per variant / push / fault, a column per command)."""
    from reemc_tools.preflight.report import heatmaps

    (h,) = heatmaps(results, overview=True)
    heatmap_png(h, path, title=title, row_h=0.3)


def save_all(maps: Sequence[Heatmap], out: Path, prefix: str = "heatmap_") -> list[tuple[str, str]]:
    """Every heatmap as `out/<prefix><group>.png`; returns (title, relative path) pairs."""
    made = []
    for h in maps:
        safe = "".join(c if c.isalnum() or c in "_-" else "_" for c in h.axis)
        p = out / f"{prefix}{safe}.png"
        heatmap_png(h, p)
        made.append((f"heatmap: {h.axis}", p.name))
    return made
