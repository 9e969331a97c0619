"""The preflight's functional core: one run's measurements, the verdict, report.json and report.md.

Everything here is pure (plain data in, plain data out; no DDS, no processes, no files), so the
verdict logic is unit-tested on synthetic runs.

Definitions (they are what report.md states):

- **fell**: the base (ground truth) went below `FALL_HEIGHT_M` (0.7 m, the demo's and the MDP's
  termination height), or the node reported a fall (`DAMPING` for `fall` / `base_too_low`).
- **tracking error** per axis: the mean over ticks of |command − measured| (vx, vy in m/s in the
  heading frame, yaw rate in rad/s), the evaluator's definition (`reemc_train.evaluate`), with
  the command the node applied (the script clamped and rate-limited as the node does), over
  the window from `SETTLE_S` after the node started WALKING to the end of the run (or the fall).
  A run tracks when all three are ≤ `TRACKING_LIMIT`.
- **GO** when no scenario fell and at least `TRACKING_SHARE` of the runs track.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from sim_bridge.scenario import node_rate_limited

from reemc_tools.policy_state import transitions

FloatArray = npt.NDArray[np.float64]

FALL_HEIGHT_M = 0.7
SETTLE_S = 2.0
TRACKING_LIMIT = 0.15
TRACKING_SHARE = 0.95
FALL_REASONS = ("fall", "base_too_low")


@dataclass
class RunData:
    """What one scenario run recorded (sim time, s). Arrays are per ground-truth tick."""

    t: FloatArray  # (n,)
    pos: FloatArray  # (n, 3) world
    quat: FloatArray  # (n, 4) w, x, y, z
    lin_vel_base: FloatArray  # (n, 3) base frame
    ang_vel_base: FloatArray  # (n, 3) base frame
    command: FloatArray  # (n, 3) the scenario's command at each t (vx, vy, yaw rate)
    states: list[dict[str, Any]] = field(default_factory=list)  # /policy/state payloads


@dataclass
class ScenarioMeta:
    """What the report needs to know about a scenario (from the battery)."""

    name: str
    axis: str | None = None
    axis_value: float | None = None
    command_label: str = ""
    quick: bool = False
    seed: int = 0
    duration_s: float = 0.0
    variant: dict[str, Any] = field(default_factory=dict)


@dataclass
class ScenarioResult:
    """One row of report.json."""

    name: str
    axis: str | None
    axis_value: float | None
    command_label: str
    quick: bool
    seed: int
    duration_s: float
    variant: dict[str, Any]
    fell: bool
    fall_time_s: float | None
    fall_reason: str | None
    #: the node's mode when the robot fell: STANDING (its stand-up ramp, before the policy
    #: ran) or WALKING (the policy)
    fall_phase: str | None
    walking_since_s: float | None
    err_vx: float | None
    err_vy: float | None
    err_yaw: float | None
    tracking_error: float | None  # the worst of the three
    tracking_ok: bool
    samples: int
    sim_time_s: float
    min_height_m: float | None
    transitions: list[dict[str, Any]]
    counters: dict[str, Any]
    bridge: dict[str, Any]
    wall_s: float = 0.0
    error: str | None = None
    bag: str | None = None
    run_dir: str | None = None

    @property
    def passed(self) -> bool:
        return self.error is None and not self.fell and self.tracking_ok

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["passed"] = self.passed
        return d


# ---------------------------------------------------------------------------------------------
# kinematics


def rotate(quat: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate vectors v (n, 3) by unit quaternions (n, 4) w, x, y, z (body -> world)."""
    w, x, y, z = quat[:, 0:1], quat[:, 1:2], quat[:, 2:3], quat[:, 3:4]
    u = np.concatenate([x, y, z], axis=1)
    t = 2.0 * np.cross(u, v)
    return np.asarray(v + w * t + np.cross(u, t), dtype=np.float64)


def yaw_of(quat: FloatArray) -> FloatArray:
    w, x, y, z = quat[:, 0], quat[:, 1], quat[:, 2], quat[:, 3]
    return np.asarray(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)), dtype=np.float64)


def heading_velocity(run: RunData) -> FloatArray:
    """(n, 3): vx, vy in the heading (yaw-only) frame and the world yaw rate."""
    n = len(run.t)
    if n == 0:
        return np.zeros((0, 3))
    v_world = rotate(run.quat, run.lin_vel_base)
    w_world = rotate(run.quat, run.ang_vel_base)
    psi = yaw_of(run.quat)
    c, s = np.cos(psi), np.sin(psi)
    vx = c * v_world[:, 0] + s * v_world[:, 1]
    vy = -s * v_world[:, 0] + c * v_world[:, 1]
    return np.stack([vx, vy, w_world[:, 2]], axis=1)


# ---------------------------------------------------------------------------------------------
# safety states


def reason_kind(tr: Mapping[str, Any]) -> str:
    r = tr.get("reason")
    if isinstance(r, Mapping):
        return str(r.get("kind", ""))
    return str(r or "")


def mode_at(trs: Sequence[Mapping[str, Any]], t: float) -> str | None:
    """The node's mode just before time t (a DAMPING entered at t itself does not count)."""
    mode = None
    for tr in trs:
        at = float(tr.get("at") or 0.0)
        if at < t - 1e-9 or (at <= t + 1e-9 and tr.get("to") != "DAMPING"):
            mode = str(tr.get("to"))
    return mode


def last_counters(states: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The node's counters from its latest /policy/state (the highest tick count)."""
    best: dict[str, Any] = {}
    for s in states:
        c = s.get("counters")
        if isinstance(c, Mapping) and int(c.get("ticks", 0)) >= int(best.get("ticks", -1)):
            best = dict(c)
    return best


# ---------------------------------------------------------------------------------------------
# one run


def applied_command(run: RunData, walking_since: float) -> FloatArray:
    """(n, 3): the command the node gave the policy at each of `run.t`.

    The node clamps and rate-limits what it is sent (`NODE_CMD_MAX_RATE`, its defaults), so a
    script's new command reaches the policy over up to a second: measured against the script,
    a policy would be charged for the node's own filter (in the `random` scripts, most of the
    error). The filter is replayed per tick from the script; /policy/state reports the node's
    command too, but a few times a second of sim time only (linear between them it was off by
    up to 0.1 m/s at each change)."""
    if len(run.t) == 0:
        return np.zeros((0, 3))
    dt = float(np.median(np.diff(run.t))) if len(run.t) > 1 else 0.0
    return node_rate_limited(run.t, run.command, walking_since, dt)


def _sorted_unique(run: RunData) -> RunData:
    """Ticks in time order, each once (lockstep republishes a tick's sample)."""
    if len(run.t) == 0:
        return run
    t = np.asarray(run.t, dtype=np.float64)
    order = np.argsort(t, kind="stable")
    _, first = np.unique(t[order], return_index=True)
    idx = order[first]
    return RunData(
        t=t[idx],
        pos=np.asarray(run.pos)[idx],
        quat=np.asarray(run.quat)[idx],
        lin_vel_base=np.asarray(run.lin_vel_base)[idx],
        ang_vel_base=np.asarray(run.ang_vel_base)[idx],
        command=np.asarray(run.command)[idx],
        states=run.states,
    )


def evaluate_run(
    meta: ScenarioMeta,
    run: RunData,
    bridge: Mapping[str, Any] | None = None,
    settle_s: float = SETTLE_S,
    limit: float = TRACKING_LIMIT,
    wall_s: float = 0.0,
    error: str | None = None,
) -> ScenarioResult:
    """Measure one scenario run: fall, tracking errors, safety transitions, counters."""
    run = _sorted_unique(run)
    trs = transitions(run.states)
    n = len(run.t)
    z = run.pos[:, 2] if n else np.zeros(0)
    fall_time: float | None = None
    fall_reason: str | None = None
    below = np.nonzero(z < FALL_HEIGHT_M)[0]
    if len(below):
        fall_time = float(run.t[below[0]])
        fall_reason = f"base below {FALL_HEIGHT_M} m"
    for tr in trs:
        if tr.get("to") == "DAMPING" and reason_kind(tr) in FALL_REASONS:
            at = float(tr.get("at") or 0.0)
            if fall_time is None or at < fall_time:
                fall_time, fall_reason = at, f"node: {reason_kind(tr)}"
            break
    walking = [float(tr.get("at") or 0.0) for tr in trs if tr.get("to") == "WALKING"]
    walking_since = walking[0] if walking else None
    fall_phase = None if fall_time is None else mode_at(trs, fall_time)
    errs: list[float] | None = None
    if n and walking_since is not None:
        applied = applied_command(run, walking_since)
        lo = walking_since + settle_s
        hi = fall_time if fall_time is not None else math.inf
        keep = (run.t >= lo) & (run.t < hi)
        if keep.any():
            vel = heading_velocity(run)
            e = np.abs(applied[keep] - vel[keep]).mean(axis=0)
            errs = [float(v) for v in e]
    worst = max(errs) if errs else None
    tracking_ok = errs is not None and all(v <= limit for v in errs)
    return ScenarioResult(
        name=meta.name,
        axis=meta.axis,
        axis_value=meta.axis_value,
        command_label=meta.command_label,
        quick=meta.quick,
        seed=meta.seed,
        duration_s=meta.duration_s,
        variant=dict(meta.variant),
        fell=fall_time is not None,
        fall_time_s=fall_time,
        fall_reason=fall_reason,
        fall_phase=fall_phase,
        walking_since_s=walking_since,
        err_vx=errs[0] if errs else None,
        err_vy=errs[1] if errs else None,
        err_yaw=errs[2] if errs else None,
        tracking_error=worst,
        tracking_ok=tracking_ok,
        samples=n,
        sim_time_s=float(run.t[-1] - run.t[0]) if n else 0.0,
        min_height_m=float(z.min()) if n else None,
        transitions=trs,
        counters=last_counters(run.states),
        bridge=dict(bridge or {}),
        wall_s=wall_s,
        error=error,
    )


def failed_result(meta: ScenarioMeta, error: str, wall_s: float = 0.0) -> ScenarioResult:
    """A run that produced no measurement (crash, timeout)."""
    empty = np.zeros((0, 3))
    r = evaluate_run(
        meta,
        RunData(np.zeros(0), empty, np.zeros((0, 4)), empty, empty, empty),
        wall_s=wall_s,
        error=error,
    )
    return r


# ---------------------------------------------------------------------------------------------
# the verdict


@dataclass(frozen=True)
class Verdict:
    go: bool
    falls: list[str]
    not_tracking: list[str]
    errors: list[str]
    tracking_share: float
    runs: int

    @property
    def word(self) -> str:
        return "GO" if self.go else "NO-GO"

    def failing(self) -> list[str]:
        """Every scenario that did not pass, falls first."""
        seen: list[str] = []
        for n in (*self.falls, *self.errors, *self.not_tracking):
            if n not in seen:
                seen.append(n)
        return seen


def verdict(results: Sequence[ScenarioResult], share: float = TRACKING_SHARE) -> Verdict:
    """GO iff every run completed, none fell, and >= `share` of them track."""
    falls = [r.name for r in results if r.fell]
    errors = [r.name for r in results if r.error is not None]
    not_tracking = [r.name for r in results if not r.fell and r.error is None and not r.tracking_ok]
    n = len(results)
    tracking = sum(1 for r in results if r.tracking_ok and r.error is None)
    frac = tracking / n if n else 0.0
    go = n > 0 and not falls and not errors and frac >= share
    return Verdict(go, falls, not_tracking, errors, frac, n)


def worst_run(results: Sequence[ScenarioResult]) -> ScenarioResult | None:
    """The run to show: the earliest fall, else the largest tracking error."""
    done = [r for r in results if r.error is None and r.samples > 0]
    if not done:
        return None
    fallen = [r for r in done if r.fell]
    if fallen:
        return min(fallen, key=lambda r: r.fall_time_s or 0.0)
    return max(done, key=lambda r: r.tracking_error or 0.0)


# ---------------------------------------------------------------------------------------------
# heatmaps (data)


def parse_name(name: str) -> tuple[str, str, str]:
    """`group:row@command` -> (group, row, command); other names -> ("other", name, "run")."""
    m = re.fullmatch(r"([^:@]+):([^@]+)@(.+)", name)
    if m is None:
        return "other", name, "run"
    return m.group(1), m.group(2), m.group(3)


@dataclass
class Heatmap:
    axis: str  # the group: a box axis, "corner", "push", "fault", ...
    rows: list[str]  # row labels (axis values ascending where known)
    cols: list[str]  # command labels
    error: list[list[float | None]]  # [row][col] tracking error (None: no run / no data)
    fell: list[list[bool | None]]  # [row][col] (None: no run)
    names: list[list[str | None]]
    notes: list[list[str]] = field(default_factory=list)  # [row][col] fall time and phase


def heatmaps(results: Sequence[ScenarioResult], overview: bool = False) -> list[Heatmap]:
    """One table per group (from the names, `group:row@command`): row x command -> tracking
    error and fall. Box-axis rows are labelled with their value and sorted by it. `overview`:
    one table of every scenario, a row per `group:row`, in battery order."""
    groups: dict[str, list[tuple[str, str, ScenarioResult]]] = {}
    for r in results:
        g, row, col = parse_name(r.name)
        if overview:
            row = f"{g}:{row}" if g != "other" else row
            if r.axis_value is not None:
                row += f" ({r.axis_value:g})"
            g = "all scenarios"
        elif r.axis_value is not None:
            row = f"{row} ({r.axis_value:g})"
        groups.setdefault(g, []).append((row, col, r))
    out = []
    for g, items in groups.items():
        rows: list[str] = []
        cols: list[str] = []
        key: dict[str, float] = {}
        for row, col, r in items:
            if row not in rows:
                rows.append(row)
                key[row] = r.axis_value if r.axis_value is not None else float(len(rows))
            if col not in cols:
                cols.append(col)
        if not overview:
            rows.sort(key=lambda x: key[x])
        err: list[list[float | None]] = [[None] * len(cols) for _ in rows]
        fell: list[list[bool | None]] = [[None] * len(cols) for _ in rows]
        names: list[list[str | None]] = [[None] * len(cols) for _ in rows]
        notes: list[list[str]] = [[""] * len(cols) for _ in rows]
        for row, col, r in items:
            i, j = rows.index(row), cols.index(col)
            err[i][j], fell[i][j], names[i][j] = r.tracking_error, r.fell, r.name
            if r.fell:
                notes[i][j] = _fall_note(r, short=True)
        out.append(Heatmap(g, rows, cols, err, fell, names, notes))
    return out


# ---------------------------------------------------------------------------------------------
# report.json / report.md


def report_dict(
    results: Sequence[ScenarioResult],
    info: Mapping[str, Any],
    share: float = TRACKING_SHARE,
) -> dict[str, Any]:
    v = verdict(results, share)
    return {
        "verdict": v.word,
        "go": v.go,
        "criteria": {
            "fall_height_m": FALL_HEIGHT_M,
            "settle_s": SETTLE_S,
            "tracking_limit": TRACKING_LIMIT,
            "tracking_share_required": share,
        },
        "runs": v.runs,
        "falls": v.falls,
        "errors": v.errors,
        "not_tracking": v.not_tracking,
        "tracking_share": v.tracking_share,
        **dict(info),
        "scenarios": [r.to_dict() for r in results],
    }


def _fall_note(r: ScenarioResult, short: bool = False) -> str:
    t = "?" if r.fall_time_s is None else f"{r.fall_time_s:.{1 if short else 2}f} s"
    if not r.fall_phase:
        return t
    phase = r.fall_phase.lower()
    if short:
        phase = {"standing": "stand", "walking": "walk"}.get(phase, phase)
    return f"{t}{' ' if short else ', '}{phase}"


def _f(v: float | None, fmt: str = ".3f") -> str:
    return "–" if v is None else format(v, fmt)


def report_markdown(
    results: Sequence[ScenarioResult],
    info: Mapping[str, Any],
    images: Sequence[tuple[str, str]] = (),
    share: float = TRACKING_SHARE,
) -> str:
    """report.md: the verdict first, then why, the criteria, images and every scenario."""
    v = verdict(results, share)
    lines = [f"# Preflight: **{v.word}**", ""]
    policy = info.get("policy", "?")
    lines.append(f"Policy `{policy}`, battery `{info.get('battery', '?')}`")
    if info.get("quick"):
        lines[-1] += " (`--quick` subset)"
    lines[-1] += f": {v.runs} scenarios, {info.get('wall_s', 0.0):.0f} s wall."
    lines.append("")
    if v.go:
        lines.append(
            f"No scenario fell and {v.tracking_share:.0%} of the runs tracked their commands."
        )
    else:
        if v.falls:
            by = {r.name: r for r in results}
            lines.append(
                f"**Fell ({len(v.falls)}):** "
                + ", ".join(f"`{n}` ({_fall_note(by[n])})" for n in v.falls)
            )
            lines.append("")
            standing = [n for n in v.falls if by[n].fall_phase == "STANDING"]
            if standing:
                lines.append(
                    f"{len(standing)} of these fell while the node was STANDING (its stand-up "
                    "ramp, before the policy ran)."
                )
                lines.append("")
        if v.errors:
            lines.append(
                f"**Did not complete ({len(v.errors)}):** " + ", ".join(f"`{n}`" for n in v.errors)
            )
            lines.append("")
        lines.append(
            f"Tracking: {v.tracking_share:.0%} of the runs within the limit "
            f"(required ≥ {share:.0%})"
            + (
                "; not tracking: " + ", ".join(f"`{n}`" for n in v.not_tracking)
                if v.not_tracking
                else ""
            )
            + "."
        )
    lines += [
        "",
        "## Criteria",
        "",
        f"- **GO** needs: no fall in any scenario (base below {FALL_HEIGHT_M} m in ground truth, "
        "or the node's DAMPING for a fall), every scenario completed, and mean tracking error "
        f"≤ {TRACKING_LIMIT} on ≥ {share:.0%} of the runs.",
        "- Tracking error: per axis the mean over ticks of |command − measured| (vx, vy m/s in "
        f"the heading frame, yaw rate rad/s), from {SETTLE_S:g} s after the node entered "
        "WALKING to the end of the run; a run tracks when all three are within the limit. "
        "The command is the one the node applied (the script clamped and rate-limited as the "
        "node does): scripts whose command changes (side, turn, random) include the policy's "
        "response to each change, not the node's filter.",
        "- Every run: `policy_node` + `sim_bridge` over DDS in lockstep, each in its own "
        "private network namespace (`unshare -n`, loopback only) with its own ROS_DOMAIN_ID.",
        "",
    ]
    # (a run cut short after its fall may time out the tick it was stopped at: harmless)
    late = [
        r.name
        for r in results
        if int(r.bridge.get("lockstep_timeouts") or 0) > 0
        and not r.bridge.get("cut_short_after_fall")
    ]
    if late:
        lines += [
            f"**Warning:** {len(late)} run(s) had lockstep timeouts (the bridge stepped without "
            "the node's answer: an overloaded machine; those runs are not reproducible): "
            + ", ".join(f"`{n}`" for n in late),
            "",
        ]
    if images:
        lines += ["## Figures", ""]
        for title, rel in images:
            lines += [f"**{title}**", "", f"![{title}]({rel})", ""]
    lines += [
        "## Scenarios",
        "",
        "| scenario | result | fell at (s) | err vx | err vy | err yaw | transitions |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        if r.error is not None:
            res = "ERROR"
        elif r.fell:
            res = "**FELL**" + (f" ({r.fall_phase.lower()})" if r.fall_phase else "")
        elif not r.tracking_ok:
            res = "tracking"
        else:
            res = "ok"
        trs = " → ".join(f"{t.get('to')}@{float(t.get('at') or 0.0):.2f}" for t in r.transitions)
        lines.append(
            f"| `{r.name}` | {res} | {_f(r.fall_time_s, '.2f')} | {_f(r.err_vx)} | "
            f"{_f(r.err_vy)} | {_f(r.err_yaw)} | {trs} |"
        )
    if any(r.error for r in results):
        lines += ["", "## Errors", ""]
        for r in results:
            if r.error:
                lines.append(f"- `{r.name}`: {r.error}")
    lines.append("")
    return "\n".join(lines)
