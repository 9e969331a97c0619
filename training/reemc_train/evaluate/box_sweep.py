"""The robustness box (sim_bridge/box.py) swept in plain MuJoCo, and the preflight's scenarios.

What issue 13 asks a policy ready for the robot to show, DR off otherwise:
- a sweep per axis (five points from one extreme to the other) and combined corners with every
  axis at half its extreme (a 16-run orthogonal array over the nine axes: each axis at each
  sign equally often, every pair balanced), each over commands across the ranges: no fall, mean
  tracking error <= 0.15 on >= 95 % of runs;
- commands changed at random every 1-2 s for 20 s, 20 sequences: no fall;
- pushes of 0.2 s from 8 directions up to 200 N while walking at 0.5 m/s: no fall.

The same `Variant`s and `Scenario`s the bridge plays over DDS (`launch_scripts/preflight`), so
the two routes can be compared (`run_scenarios`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from sim_bridge import box
from sim_bridge.scenario import (
    NODE_CMD_MAX_RATE,
    CommandRanges,
    CommandScript,
    RandomCommands,
    Scenario,
    node_rate_limited,
    tick_time,
)
from sim_bridge.variant import Variant

from reemc_train.evaluate.batch import Episode, Outcome, run_batch
from reemc_train.evaluate.rollout import Evaluator, Push

# commands across the ranges: each axis at its ends alone, walking speeds, standing, and the
# corners where sidestep, turn and full speed combine
BOX_COMMANDS: tuple[tuple[float, float, float], ...] = (
    (1.0, 0.0, 0.0),
    (0.5, 0.0, 0.0),
    (-0.3, 0.0, 0.0),
    (0.0, 0.3, 0.0),
    (0.0, -0.3, 0.0),
    (0.0, 0.0, 0.5),
    (0.0, 0.0, -0.5),
    (0.0, 0.0, 0.0),
    (1.0, 0.3, 0.5),
    (1.0, -0.3, -0.5),
    (0.5, 0.3, -0.5),
    (-0.3, -0.3, 0.5),
)
QUICK_COMMANDS = ((1.0, 0.0, 0.0), (0.0, 0.3, 0.5), (0.0, 0.0, 0.0))
EPISODE_S = 12.0
TRACKING_MAX = 0.15  # mean |error| after the 2 s settle, each of vx, vy, yaw
TRACKING_SHARE_MIN = 0.95
RANDOM_SEQUENCES, RANDOM_S = 20, 20.0
PUSH_FORCES_N = (100.0, box.PUSH_MAX_N)
PUSH_ONSETS_S = (5.0, 5.5)  # two points of the 1 s gait cycle


def _hadamard16() -> np.ndarray:
    h = np.array([[1]])
    for _ in range(4):
        h = np.block([[h, h], [h, -h]])
    return h


def half_corners() -> list[dict[str, float]]:
    """16 corners, each axis at half its extreme toward lo (-1) or hi (+1): columns 1..9 of a
    16x16 Hadamard matrix (an orthogonal array, strength 2)."""
    signs = _hadamard16()[:, 1 : 1 + len(box.AXES)]
    out = []
    for row in signs:
        pt = {}
        for a, s in zip(box.AXES, row, strict=True):
            lo, hi = a.half()
            pt[a.name] = hi if s > 0 else lo
        out.append(pt)
    return out


def axis_points(n: int = 5) -> list[tuple[str, float]]:
    """(axis, value) for each axis at n points from lo to hi, nominal left out."""
    return [(a.name, v) for a in box.AXES for v in a.points(n) if not math.isclose(v, a.nominal)]


def _variant(ev: Evaluator, name: str, **axes: float) -> Variant:
    return Variant.from_box(name=name, model_mass=ev.robot.mass, **axes)


def box_episodes(ev: Evaluator, quick: bool = False) -> list[Episode]:
    """Every episode of the sweep, labelled `group|axis|value` for the report."""
    cmds = QUICK_COMMANDS if quick else BOX_COMMANDS
    eps: list[Episode] = []
    for c in cmds:
        eps.append(Episode(Variant(), c, label="nominal||"))
    points = [(a.name, v) for a in box.AXES for v in (a.lo, a.hi) if v != a.nominal]
    for axis, v in points if quick else axis_points():
        var = _variant(ev, f"{axis}={v:g}", **{axis: v})
        eps += [Episode(var, c, label=f"axis|{axis}|{v:g}") for c in cmds]
    for i, pt in enumerate(half_corners()[: 4 if quick else None]):
        var = _variant(ev, f"corner{i}", **pt)
        eps += [Episode(var, c, label=f"corner|{i}|") for c in cmds]
    # reported, not required (DESIGN §9): PAL's own position gains on every leg joint
    pal = Variant(name="pal_gains", gains=(box.PAL_KP, box.PAL_KD))
    eps += [Episode(pal, c, label="reported|pal_gains|") for c in cmds]
    ranges = CommandRanges.from_contract(ev.policy.meta)
    for s in range(4 if quick else RANDOM_SEQUENCES):
        script = CommandScript(random=RandomCommands(0.0, box.COMMAND_CHANGE_S, seed=s))
        eps.append(
            Episode(
                Variant(),
                lambda t, sc=script: sc.command_at(t, ranges),
                seed=s,
                label=f"random|{s}|",
            )
        )
    for f in PUSH_FORCES_N:
        for d in range(8):
            ang = 2 * math.pi * d / 8
            for onset in PUSH_ONSETS_S[:1] if quick else PUSH_ONSETS_S:
                push = Push(onset, box.PUSH_DURATION_S, (f * math.cos(ang), f * math.sin(ang)))
                eps.append(
                    Episode(Variant(), (0.5, 0.0, 0.0), (push,), label=f"push|{d * 45}|{f:g}")
                )
    return eps


BOX_GROUPS = ("nominal", "axis", "corner")


def fall_label(row: dict[str, Any]) -> str:
    """What a reader needs to find a fall again: the variant and the command it walked."""
    if row["group"] == "random":
        return f"random sequence {row['axis']}"
    if row["group"] == "push":
        return f"push from {row['axis']} deg, {row['value']} N"
    c = ", ".join(f"{x:+.1f}" for x in row["command"])
    return f"{row['variant']} at ({c})"


def fallen(rep: dict[str, Any], groups: tuple[str, ...] = BOX_GROUPS) -> list[str]:
    """The falls of a report's rows in these groups, labelled (reports written before the
    labels carried the command have only `group|axis|value` in their `fallen` lists)."""
    return [fall_label(r) for r in rep["rows"] if r["fell"] and r["group"] in groups]


def _judge(rows: list[dict[str, Any]], tracked: bool) -> dict[str, Any]:
    n = len(rows)
    fell = [r for r in rows if r["fell"]]
    out: dict[str, Any] = {"runs": n, "falls": len(fell), "fallen": [fall_label(r) for r in fell]}
    if tracked:
        ok = [not r["fell"] and r["err_max"] <= TRACKING_MAX for r in rows]
        out["tracking_share"] = sum(ok) / n if n else 0.0
        out["worst_tracking"] = max((r["err_max"] for r in rows if not r["fell"]), default=None)
    return out


def sweep(ev: Evaluator, quick: bool = False, duration_s: float = EPISODE_S) -> dict[str, Any]:
    """The whole box in one batch; a report with the verdicts issue 13 asks for."""
    eps = box_episodes(ev, quick)
    outs = run_batch(ev, eps, max(duration_s, RANDOM_S))
    rows = []
    for o in outs:
        s = _clip(o, RANDOM_S if o.episode.label.startswith("random") else duration_s)
        group, axis, value = o.episode.label.split("|")
        rows.append({**s, "group": group, "axis": axis, "value": value})
    box_rows = [r for r in rows if r["group"] in BOX_GROUPS]
    report = {
        "episode_s": duration_s,
        "axes": [a.__dict__ for a in box.AXES],
        "rows": rows,
        "box": _judge(box_rows, tracked=True),
        "random_commands": _judge([r for r in rows if r["group"] == "random"], tracked=False),
        "pushes": _judge([r for r in rows if r["group"] == "push"], tracked=False),
        "pal_gains": _judge([r for r in rows if r["axis"] == "pal_gains"], tracked=True),
    }
    report["verdicts"] = box_verdicts(report)
    return report


def _clip(o: Outcome, duration_s: float) -> dict[str, Any]:
    """An outcome's summary over its first `duration_s` (the batch ran to the longest)."""
    m = o.t <= duration_s + 1e-9
    fell = o.fell and o.fall_time_s is not None and o.fall_time_s <= duration_s + 1e-9
    cut = Outcome(
        o.episode,
        o.t[m],
        o.cmd[m],
        o.vel[m],
        o.base[m],
        fell,
        o.fall_time_s if fell else None,
        o.fall_reasons if fell else [],
        o.walk_start_s,
        o.leg_distance[m],
        o.legs_touching[m],
        o.sole_lateral[m],
    )
    return cut.summary()


def box_verdicts(rep: dict[str, Any]) -> list[tuple[str, str, bool]]:
    b, rc, p = rep["box"], rep["random_commands"], rep["pushes"]
    return [
        (
            "box: no fall at any command, every single-axis point and half-extreme corner",
            f"{b['falls']} falls in {b['runs']} runs",
            b["falls"] == 0,
        ),
        (
            f"box: mean tracking error <= {TRACKING_MAX} on >= {TRACKING_SHARE_MIN:.0%} of runs",
            f"{b['tracking_share']:.1%}",
            b["tracking_share"] >= TRACKING_SHARE_MIN,
        ),
        (
            f"commands changed every {box.COMMAND_CHANGE_S[0]:g}-{box.COMMAND_CHANGE_S[1]:g} s"
            f" for {RANDOM_S:g} s: no fall",
            f"{rc['falls']} falls in {rc['runs']} sequences",
            rc["falls"] == 0,
        ),
        (
            f"pushes {box.PUSH_DURATION_S} s, 8 directions, up to {box.PUSH_MAX_N:g} N at 0.5 m/s:"
            " no fall",
            f"{p['falls']} falls in {p['runs']}",
            p["falls"] == 0,
        ),
    ]


def plot_heatmaps(rep: dict[str, Any], out: Path) -> list[Path]:
    """One heatmap per axis: value x command, colour = mean tracking error, X = fell."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in rep["rows"] if r["group"] in ("axis", "nominal")]

    def key(r: dict[str, Any]) -> tuple[float, ...]:
        return tuple(round(c, 3) for c in r["command"])  # float32 in the report

    cmds = sorted({key(r) for r in rows}, key=BOX_COMMANDS.index)
    fig, axs = plt.subplots(3, 3, figsize=(18, 14), gridspec_kw={"hspace": 0.55})
    for ax, a in zip(axs.flat, box.AXES, strict=True):
        vals = sorted({float(r["value"]) for r in rows if r["axis"] == a.name} | {a.nominal})
        grid = np.full((len(vals), len(cmds)), np.nan)
        fell = np.zeros_like(grid, bool)
        for r in rows:
            if r["axis"] == a.name:
                v = float(r["value"])
            elif r["group"] == "nominal":
                v = a.nominal
            else:
                continue
            i, j = vals.index(v), cmds.index(key(r))
            grid[i, j] = r["err_max"]
            fell[i, j] = r["fell"]
        im = ax.imshow(grid, cmap="viridis_r", vmin=0.0, vmax=0.3, aspect="auto")
        for i, j in zip(*np.nonzero(fell), strict=True):
            ax.text(j, i, "X", ha="center", va="center", color="red", fontsize=12, weight="bold")
        ax.set_yticks(range(len(vals)), [f"{v:g}" for v in vals])
        ax.set_xticks(
            range(len(cmds)), [",".join(f"{x:g}" for x in c) for c in cmds], rotation=60, fontsize=7
        )
        ax.set_title(f"{a.name} ({a.unit})", fontsize=10)
    fig.colorbar(im, ax=axs, shrink=0.6, label="worst mean tracking error (m/s, rad/s); X = fell")
    fig.suptitle("robustness box, plain MuJoCo: axis value x command")
    path = out / "box_heatmaps.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return [path]


# ---------------------------------------------------------------------------------------------
# the preflight's scenarios in plain MuJoCo


def node_command_filter(
    script: CommandScript,
    ranges: CommandRanges,
    walk_s: float,
    duration_s: float,
    dt: float,
    max_rate: Sequence[float] = NODE_CMD_MAX_RATE,
) -> Callable[[float], tuple[float, float, float]]:
    """The command the node's policy gets at each tick: the script's, clamped to the ranges
    and rate limited from zero at WALKING's start (`policy_node::core::command`), as a function
    of sim time on the tick grid."""
    n = int(round(duration_s / dt)) + 2
    t = [tick_time(k, dt) for k in range(n)]
    sent = [script.command_at(tk, ranges) for tk in t]  # clamped to the ranges
    start = tick_time(int(round(walk_s / dt)), dt)
    table = node_rate_limited(t, sent, start, dt, max_rate)

    def at(t: float) -> tuple[float, float, float]:
        c = table[min(int(round(t / dt)), n - 1)]
        return (float(c[0]), float(c[1]), float(c[2]))

    return at


def scenario_episode(ev: Evaluator, sc: Scenario, walk_s: float = 0.0) -> Episode:
    """A scenario as a plain-MuJoCo episode: its robot, pushes and command script, filtered
    as the node filters it from `walk_s` on, tracking judged against that filtered command
    (as the preflight judges it: the command the node applied). Faults are the DDS route's
    (sensor dropouts and dropped commands have no plain-MuJoCo counterpart)."""
    ranges = CommandRanges.from_contract(ev.policy.meta)
    pushes = tuple(Push(p.start_s, p.duration_s, (p.force_xy[0], p.force_xy[1])) for p in sc.pushes)
    dt = ev.robot.control_period_s
    return Episode(
        sc.variant,
        node_command_filter(sc.commands, ranges, walk_s, sc.duration_s, dt),
        pushes,
        seed=sc.seed,
        label=sc.name,
    )


def run_scenarios(
    ev: Evaluator, scenarios: Sequence[Scenario], walk_s: float = 0.0
) -> list[dict[str, Any]]:
    """Each scenario's summary (the batch's keys), the policy starting at `walk_s` after
    standing at the default pose (the node's STANDING); scenarios of one duration run
    together."""
    out: dict[str, dict[str, Any]] = {}
    for dur in sorted({sc.duration_s for sc in scenarios}):
        group = [sc for sc in scenarios if sc.duration_s == dur]
        eps = [scenario_episode(ev, sc, walk_s) for sc in group]
        for sc, o in zip(group, run_batch(ev, eps, dur, stand_s=walk_s), strict=True):
            out[sc.name] = o.summary()
    return [out[sc.name] for sc in scenarios]
