"""The nominal targets a policy is judged by, as data: one row per criterion (what it measures,
its threshold, how it compares), looped over by `verdicts`. Each threshold is written once, here,
and formats its own label.

Like mjlab's term tables (`RewardTermCfg(func, weight, params)`): adding a target is adding a
row.
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

# gait thresholds (issue 3 names the criteria, not the numbers): contact must follow the clock well
# above the 60 % a foot that never lifts scores against a 0.4 s swing in a 1.0 s cycle
GAIT_MATCH_MIN = 0.75
SLIP_MEAN_MAX, SLIP_WORST_MAX = 0.10, 0.20  # m/s, stance-foot horizontal speed
BASE_HEIGHT_BAND = (0.75, 0.85)  # m, "near 0.8 m"
FORWARD_ERR_MAX = 0.15  # m/s, 1.0 m/s forward over 20 s
GRID_NO_FALL_MIN = 0.95
GRID_TRACKING_MAX = 0.1  # mean |error| over 20 s, each of vx, vy (m/s), yaw (rad/s)
GRID_TRACKING_SHARE_MIN = 0.90
STANDING_EXCURSION_MAX = 0.2  # m
PUSH_SURVIVAL_MIN = 0.8
PUSH_N, PUSH_S = 50.0, 0.2  # the lateral push trial's force and duration, at 0.5 m/s
# issue 22's release targets for a successor policy, on the nominal robot (DR off)
SPEED_TARGETS = (1.0, 0.5)  # m/s forward
SPEED_DEV_MAX = 0.05  # m/s, mean forward speed after the settling time

_CMP: dict[str, Callable[[Any, Any], bool]] = {
    "<=": operator.le,
    "<": operator.lt,
    ">=": operator.ge,
    "holds": lambda v, _t: bool(v),  # a composite condition the measure computed
}


@dataclass(frozen=True)
class Criterion:
    """`measure(part)` gives the named values of one report part (None: not applicable);
    `value` names the one compared with `threshold` by `compare`; a run that fell never meets
    it when `no_fall`. `label` and `shown` are format strings over the values, the threshold
    (`{threshold}`) and the part's name (`{part}`)."""

    label: str
    measure: Callable[[dict[str, Any]], dict[str, Any] | None]
    value: str
    compare: str
    threshold: float
    shown: str
    no_fall: bool = False

    def judge(self, part_name: str, part: dict[str, Any]) -> tuple[str, str, bool] | None:
        m = self.measure(part)
        if m is None:
            return None
        pct = f"{self.threshold * 100:.0f} %"
        fmt = {**m, "threshold": self.threshold, "pct": pct, "part": part_name}
        ok = _CMP[self.compare](m[self.value], self.threshold)
        if self.no_fall:
            ok = ok and not m["fell"]
        return self.label.format(**fmt), self.shown.format(**fmt), bool(ok)


def grid_pass(s: dict[str, Any]) -> bool:
    """The whole 20 s counts, the start from standing included ("walked for 20 s")."""
    return (
        (not s["fell"])
        and s["err_vx_full"] <= GRID_TRACKING_MAX
        and s["err_vy_full"] <= GRID_TRACKING_MAX
        and s["err_yaw_full"] <= GRID_TRACKING_MAX
    )


def walking_rows(part: dict[str, Any]) -> list[dict[str, Any]]:
    """Grid commands that ask for motion and did not fall: where the gait is judged."""
    return [r for r in part["grid"] if not r["fell"] and any(c != 0.0 for c in r["command"])]


def gait_figures(part: dict[str, Any]) -> dict[str, Any] | None:
    rows = walking_rows(part)
    if not rows:
        return None
    slip = [r["stance_slip_m_s"] for r in rows]
    worst = max(rows, key=lambda r: r["stance_slip_m_s"])
    left = float(np.mean([r["contact_match_left"] for r in rows]))
    right = float(np.mean([r["contact_match_right"] for r in rows]))
    return {
        "contact_match_left": left,
        "contact_match_right": right,
        "contact_match_min": min(left, right),
        "slip_mean": float(np.mean(slip)),
        "slip_worst": float(max(slip)),
        "slip_worst_command": worst["command"],
        "slip_worst_at": ", ".join(f"{x:+.1f}" for x in worst["command"]),
        "base_height": float(np.mean([r["base_height_mean"] for r in rows])),
    }


def _forward(part: dict[str, Any]) -> dict[str, Any] | None:
    f = part["forward_1ms"]
    return None if f is None else {"err": f["err_vx_full"], "fell": f["fell"]}


def _standing(part: dict[str, Any]) -> dict[str, Any] | None:
    s = part["standing"]
    if s is None:
        return None
    # steps on the spot (feet leaving the floor after the settling time); reports older than
    # the count have none
    steps = f"{s.get('liftoffs_left', '?')}/{s.get('liftoffs_right', '?')}"
    return {
        "ex": s["max_excursion_xy_m"],
        "drift": s["drift_xy_m"],
        "fell": s["fell"],
        "steps": steps,
    }


def _slip(part: dict[str, Any]) -> dict[str, Any] | None:
    g = gait_figures(part)
    if g is None:
        return None
    return {**g, "within": g["slip_mean"] <= SLIP_MEAN_MAX and g["slip_worst"] <= SLIP_WORST_MAX}


def _base_height(part: dict[str, Any]) -> dict[str, Any] | None:
    g = gait_figures(part)
    if g is None:
        return None
    lo, hi = BASE_HEIGHT_BAND
    return {**g, "within": lo <= g["base_height"] <= hi}


def _push(part: dict[str, Any]) -> dict[str, Any] | None:
    p = part.get("push_50N_0.2s")
    return None if p is None else {"share": p["survival_share"], "n": len(p["trials"])}


CRITERIA: tuple[Criterion, ...] = (
    Criterion(
        "{part}: 1.0 m/s forward, mean vx error <= {threshold} m/s over 20 s, no fall",
        _forward,
        "err",
        "<=",
        FORWARD_ERR_MAX,
        "{err:.3f} m/s, fell={fell}",
        no_fall=True,
    ),
    Criterion(
        "{part}: grid, >= {pct} of commands without a fall",
        lambda p: {"share": p["no_fall_share"]},
        "share",
        ">=",
        GRID_NO_FALL_MIN,
        "{share:.0%}",
    ),
    Criterion(
        "{part}: grid, mean tracking error over 20 s <= "
        + f"{GRID_TRACKING_MAX:g}"
        + " (vx, vy m/s; yaw rad/s) on >= {pct}",
        lambda p: {"share": p["tracking_pass_share"]},
        "share",
        ">=",
        GRID_TRACKING_SHARE_MIN,
        "{share:.0%}",
    ),
    Criterion(
        "{part}: standing at zero command stays within {threshold} m of its start for 20 s,"
        " no fall",
        _standing,
        "ex",
        "<",
        STANDING_EXCURSION_MAX,
        "{ex:.3f} m (end {drift:.3f} m, steps left/right {steps}), fell={fell}",
        no_fall=True,
    ),
    Criterion(
        "{part}: feet follow the clock >= {threshold:.0%} of the time (each foot, mean over"
        " walking commands)",
        _slip,
        "contact_match_min",
        ">=",
        GAIT_MATCH_MIN,
        "{contact_match_left:.0%} / {contact_match_right:.0%}",
    ),
    Criterion(
        "{part}: stance-foot slip <= "
        + f"{SLIP_MEAN_MAX} m/s mean and <= {SLIP_WORST_MAX} m/s"
        + " on every walking command",
        _slip,
        "within",
        "holds",
        1.0,
        "{slip_mean:.3f} mean, {slip_worst:.3f} worst at ({slip_worst_at})",
    ),
    Criterion(
        "{part}: base height " + f"{BASE_HEIGHT_BAND[0]}-{BASE_HEIGHT_BAND[1]}" + " m (mean over"
        " walking commands)",
        _base_height,
        "within",
        "holds",
        1.0,
        "{base_height:.3f} m",
    ),
    Criterion(
        "{part}: lateral push " + f"{PUSH_N:.0f} N for {PUSH_S} s" + " at 0.5 m/s survived in"
        " >= {pct} of {n} trials",
        _push,
        "share",
        ">=",
        PUSH_SURVIVAL_MIN,
        "{share:.0%}",
    ),
)

PARTS = (("dr_off", "DR off"), ("dr_on", "DR on"))


def grid_row(part: dict[str, Any], command: tuple[float, float, float]) -> dict[str, Any] | None:
    for r in part["grid"]:
        if all(abs(a - b) < 1e-6 for a, b in zip(r["command"], command, strict=True)):
            return r
    return None


def _speed(target: float) -> Callable[[dict[str, Any]], dict[str, Any] | None]:
    def measure(part: dict[str, Any]) -> dict[str, Any] | None:
        # 1.0 m/s has its own run (the forward target's); other speeds are grid commands
        r = part["forward_1ms"] if target == 1.0 else grid_row(part, (target, 0.0, 0.0))
        if r is None:
            return None
        return {"vx": r["mean_vx"], "dev": abs(r["mean_vx"] - target), "fell": r["fell"]}

    return measure


def release_criteria(baseline_tracking: float) -> tuple[Criterion, ...]:
    """Issue 22's nominal-tracking targets for a policy that replaces another: its mean forward
    speed within SPEED_DEV_MAX of each SPEED_TARGETS command, and its grid tracking share no
    worse than the baseline's (the policy it replaces, measured by the same evaluator)."""
    speed = tuple(
        Criterion(
            "{part}: " + f"{t:.1f} m/s forward" + ", mean vx within {threshold} m/s, no fall",
            _speed(t),
            "dev",
            "<=",
            SPEED_DEV_MAX,
            "{vx:.3f} m/s, fell={fell}",
            no_fall=True,
        )
        for t in SPEED_TARGETS
    )
    tracking = Criterion(
        "{part}: grid tracking share >= the baseline's " + f"{baseline_tracking:.1%}",
        lambda p: {"share": p["tracking_pass_share"]},
        "share",
        ">=",
        baseline_tracking,
        "{share:.1%}",
    )
    return (*speed, tracking)


def release_verdicts(rep: dict[str, Any], baseline: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """`release_criteria` on the nominal robot (DR off), against a baseline's report.json."""
    crit = release_criteria(baseline["dr_off"]["tracking_pass_share"])
    return [v for c in crit if (v := c.judge("DR off", rep["dr_off"])) is not None]


def verdicts(rep: dict[str, Any]) -> list[tuple[str, str, bool]]:
    """The acceptance criteria of the first policy (issue 3), each (criterion, measured, met)."""
    out = []
    for key, name in PARTS:
        for c in CRITERIA:
            v = c.judge(name, rep[key])
            if v is not None:
                out.append(v)
    return out
